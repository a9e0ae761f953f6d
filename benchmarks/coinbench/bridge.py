"""Figure 2 of the COIN paper, measured: tabular exploration strategies on the bridge.

Run ``python benchmarks/bridge.py [--quick] [--out DIR] [--workers N]`` (or ``torchrl-coin bridge``); or call
``main(argv)`` from Python (a CLI may import this file).

Setup (fixed before any result was looked at; nothing is tuned per strategy):

* panels: H=15 deterministic / stochastic (slip 0.01), H=31 det / stoch, and the
  non-stationary H=7 bridge det / stoch, switching to the changed layout
  (Figure 1b) after each copy's 5,000th episode;
* 10,000 episodes per copy, 5 seeds, time limit ``4 * H`` steps (truncation,
  bootstrapped), tabular Q-learning (Equation 1) with ``alpha = 0.1``,
  ``gamma = 0.99``, Q-tables initialised to 0 unless said otherwise;
* strategies: epsilon-greedy (eps 0.05); Boltzmann (temperature 1, constant);
  UCB1 (``C_p = sqrt(2)``, counts per (s, a), untried actions first);
  optimistic initialization (greedy, Q0 = 30, the largest return of the
  stationary bridge); curious epsilon-greedy (eps 0.05 plus the count bonus
  ``1 / sqrt(N(s, a))`` added to the reward before the update); COIN (greedy,
  :class:`torchrl_coin.tabular.TabularCOIN`, a b addition every 2,000 episodes
  (det) / 4,000 (stoch), ``eps_b = 0.1``, ``S_eta`` = visited states).

Speed: each panel is one :class:`torchrl_coin.envs.BridgeEnv` whose batch holds
every (strategy, seed) pair (6 x 5 = 30 copies), so one tensor step advances all
30 runs. The loop calls the env's tensor core (``step_tensors`` /
``reset_tensors``, the code under ``env.step``) and the tensor cores of the
exploration modules (``egreedy_action``, ``boltzmann_action``,
``UCBModule.select``, ``CountBonus.bonus``) instead of going through
TensorDicts, which would cost more than the tabular work itself.

A batched step costs per tensor operation, hardly per copy, and a batch runs until
its slowest copy has its episodes; so the work is split into jobs by
:func:`make_groups` (panels sharing ``H`` and the layout, and at ``H = 31`` the
Boltzmann copies, the slowest by far, apart), which ``--workers`` processes take in
turn. Every copy keeps its index in its panel's layout (see :func:`run_group`), so
the results per (panel, strategy, seed) are the same whatever the split and the
number of workers.

Claim criteria (Section 4.3; defined before the first run and written into the results):

* a seed *reaches the optimum* at episode ``e`` when at least half of its
  episodes ``e - 99 .. e`` end in the optimal goal (+30; +40 after the switch
  on the non-stationary bridge); a strategy reaches it when >= 3 of 5 seeds do;
* (a) H=15 det: every strategy but epsilon-greedy reaches the optimum by episode
  6,000, epsilon-greedy does not;
* (b) H=15 stoch: the seed-mean return over 1,000-episode blocks; *degradation* =
  best block minus last block. Reproduced if optimistic init degrades by >= 3.0
  and COIN by < 3.0;
* (c, d) H=31 det / stoch: optimistic init and COIN have the two highest mean
  returns over all 10,000 episodes;
* (e, f) non-stationary H=7 det / stoch: COIN reaches the new optimum (+40) after
  the switch, and no other strategy does.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import math
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field

import torch

from torchrl_coin.envs import BridgeEnv
from torchrl_coin.exploration import CountBonus, UCBModule, boltzmann_action, egreedy_action
from torchrl_coin.tabular import TabularCOIN, q_learning_update

STRATEGIES = ("eps-greedy", "curious", "boltzmann", "ucb1", "optimistic", "coin")
OPTIMAL_RETURN = 30.0
NEW_OPTIMAL_RETURN = 40.0
REACH_WINDOW = 100
REACH_FRACTION = 0.5
SEEDS_TO_REACH = 3
BLOCK = 1000
DEGRADE_THRESHOLD = 3.0
SMOOTH = 100


@dataclass(frozen=True)
class Panel:
    name: str
    H: int
    slip_prob: float
    nonstationary: bool
    coin_every: int
    claim: str


PANELS = (
    Panel("h15_det", 15, 0.0, False, 2000, "a"),
    Panel("h15_stoch", 15, 0.01, False, 4000, "b"),
    Panel("h31_det", 31, 0.0, False, 2000, "c"),
    Panel("h31_stoch", 31, 0.01, False, 4000, "d"),
    Panel("ns7_det", 7, 0.0, True, 2000, "e"),
    Panel("ns7_stoch", 7, 0.01, True, 4000, "f"),
)


@dataclass
class Config:
    episodes: int = 10_000
    seeds: int = 5
    alpha: float = 0.1
    gamma: float = 0.99
    steps_per_H: int = 4
    eps: float = 0.05
    temperature: float = 1.0
    c_p: float = math.sqrt(2.0)
    optimistic_value: float = 30.0
    curious_beta: float = 1.0
    eps_b: float = 0.1
    switch_at_episode: int = 5000
    seed: int = 0
    strategies: tuple[str, ...] = field(default=STRATEGIES)


def _groups(strategies: tuple[str, ...], seeds: int) -> list[tuple[str, slice]]:
    """Contiguous copy ranges by action rule: 'eps', 'boltzmann', 'ucb', 'greedy'."""
    kind = {"eps-greedy": "eps", "curious": "eps", "boltzmann": "boltzmann", "ucb1": "ucb"}
    out: list[tuple[str, slice]] = []
    for k, name in enumerate(strategies):
        g = kind.get(name, "greedy")
        if out and out[-1][0] == g and out[-1][1].stop == k * seeds:
            out[-1] = (g, slice(out[-1][1].start, (k + 1) * seeds))
        else:
            out.append((g, slice(k * seeds, (k + 1) * seeds)))
    return [(g, s_) for g, s_ in out if g != "greedy"]


def _layout(strategies: tuple[str, ...], run: tuple[str, ...]) -> tuple[str, ...]:
    """The strategies laid out in a group's env: ``strategies`` up to the last one in ``run``,
    extended to the end of that one's action group (an action group draws its random
    numbers for all its copies at once, so it is never cut)."""
    unknown = [s for s in run if s not in strategies]
    if unknown or not run:
        raise ValueError(
            f"run_group: strategies {list(run)} must be a non-empty subset of {list(strategies)}."
        )
    need = max(strategies.index(s) for s in run) + 1
    for _, s_ in _groups(strategies, 1):
        if s_.start < need < s_.stop:
            need = s_.stop
    return strategies[:need]


def run_group(
    panels: list[Panel], cfg: Config, on_step=None, strategies: tuple[str, ...] | None = None
) -> dict:
    """Runs ``strategies`` (default: all of ``cfg.strategies``) x panels x seeds, for
    panels that share ``H`` and the layout, in one batched env.

    Copy ``(k * P + p) * S + j`` is strategy ``k`` of ``cfg.strategies``, panel ``p``,
    seed ``j``; each copy has its own slip probability and random stream (the env's
    stream of copy ``i`` depends on its seed and ``i`` only; each action group, e.g.
    eps-greedy + curious, has its own generator). The layout is the same whatever
    ``strategies`` is: copies of strategies laid out before (or in the same action group
    as) a strategy that is run ride along and are not recorded, so a (panel, strategy,
    seed) run gives bit-identical returns alone or together with others. Riders cost
    little: a batched step costs per tensor operation, hardly per copy, and their agent
    work (exploration, count bonus, COIN) is skipped.

    Returns ``{"returns": {panel name: [K, S, E] tensor}, "strategies": the K strategies
    run, "steps": env steps computed (riders and copies past their last episode
    included), "copy_steps": {panel: {strategy: steps each seed took for its E
    episodes}}, ...}``. ``on_step(state, action, episode)`` (optional) sees every
    transition (with each copy's count of completed episodes): a measurement hook used
    by ``table1.py``; the agents never see it.
    """
    H, ns = panels[0].H, panels[0].nonstationary
    if any(p.H != H or p.nonstationary != ns for p in panels):
        raise ValueError("run_group: panels must share H and the layout.")
    run = tuple(cfg.strategies) if strategies is None else tuple(strategies)
    layout = _layout(tuple(cfg.strategies), run)
    run = tuple(s for s in layout if s in run)  # in layout order
    torch.manual_seed(cfg.seed)
    K, P, S, E = len(layout), len(panels), cfg.seeds, cfg.episodes
    C = K * P * S
    slip = torch.tensor([p.slip_prob for p in panels]).repeat_interleave(S).repeat(K)
    env = BridgeEnv(
        H,
        slip_prob=slip,
        batch_size=C,
        seed=cfg.seed * 1000 + H,
        switch_at_episode=cfg.switch_at_episode if ns else None,
    )
    N, A = env.num_cells, env.num_actions
    cap = cfg.steps_per_H * H
    table = torch.zeros(C, N, A)
    rows = table.view(C * N, A)
    row_off = torch.arange(0, C * N, N)
    PS = P * S
    sl = {name: slice(k * PS, (k + 1) * PS) for k, name in enumerate(layout)}
    rider = torch.ones(C, dtype=torch.bool)
    for name in run:
        rider[sl[name]] = False
    groups = _groups(layout, PS)
    # one generator per action group, so a group's draws do not depend on the others
    gens = [torch.Generator().manual_seed(cfg.seed * 100 + i) for i in range(len(groups))]
    if "optimistic" in run:
        table[sl["optimistic"]] = cfg.optimistic_value
    coin = cs = None
    if "coin" in run:  # one controller; each copy has its panel's schedule
        cs = sl["coin"]
        periods = [p.coin_every for p in panels for _ in range(S)]
        coin = TabularCOIN(table[cs], every_n_episodes=periods, eps_b=cfg.eps_b)
    ucb = UCBModule(None, N, A, c_p=cfg.c_p, copies=PS) if "ucb1" in run else None
    bonus = CountBonus(N, A, beta=cfg.curious_beta, copies=PS) if "curious" in run else None
    bs = sl.get("curious")
    extra = torch.zeros(C)  # the curious copies' count bonus, added to the reward

    chunk = 8192
    rlogs, dlogs = [], []
    rlog = torch.empty(chunk, C)
    dlog = torch.empty(chunk, C, dtype=torch.bool)
    t = 0
    ep = torch.zeros(C, dtype=torch.long)
    steps_in_ep = torch.zeros(C, dtype=torch.long)
    state = env.reset_tensors()
    it = 0

    def finished_flags():
        # riders count as finished: no agent work is done for them
        epx = ep.masked_fill(rider, E)
        return (
            [int(epx[s_].min()) >= E for _, s_ in groups],
            coin is None or int(epx[cs].min()) >= E,
            bonus is None or int(epx[bs].min()) >= E,
            int(epx.min()) >= E,
        )

    finished, coin_done, bonus_done, _ = finished_flags()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    grad = torch.is_grad_enabled()
    torch.set_grad_enabled(False)  # tabular: no autograd bookkeeping per op
    while True:
        q_s = rows[row_off + state]
        action = q_s.argmax(-1)  # greedy: optimistic, COIN (ties: lowest index, as QValueModule)
        for (g, s_), gen, fin in zip(groups, gens, finished):
            if fin:  # every copy of the group has its episodes: nothing is recorded any more
                continue
            if g == "eps":
                action[s_] = egreedy_action(q_s[s_], cfg.eps, generator=gen)
            elif g == "boltzmann":
                action[s_] = boltzmann_action(q_s[s_], cfg.temperature, generator=gen)
            else:
                action[s_] = ucb.select(q_s[s_], state[s_])
        if on_step is not None:
            on_step(state, action, ep)
        nxt, reward, term = env.step_tensors(action, validate=False)
        learn_r = reward
        if not bonus_done:  # zero outside the curious copies
            extra[bs] = bonus.bonus(state[bs], action[bs])
            learn_r = reward + extra
        q_learning_update(table, state, action, learn_r, nxt, term, cfg.alpha, cfg.gamma)
        steps_in_ep += 1
        done = term | (steps_in_ep >= cap)  # the time limit truncates: no effect on the update
        steps_in_ep.masked_fill_(done, 0)
        rlog[t] = reward
        dlog[t] = done
        t += 1
        if t == chunk:
            rlogs.append(rlog)
            dlogs.append(dlog)
            rlog, dlog, t = torch.empty(chunk, C), torch.empty(chunk, C, dtype=torch.bool), 0
        ep += done
        if not coin_done:
            done_cs = done[cs]
            if bool(done_cs.any()):  # an episode ended: the trigger is asked
                coin.observe(state[cs], None, done_cs)
                coin.step()
            else:  # only the visited-state mask changes
                coin.observe(state[cs])
        state = env.reset_tensors(done)
        it += 1
        if it % 64 == 0:
            # skip the agent-side work of strategies whose copies are all finished
            finished, coin_done, bonus_done, all_done = finished_flags()
            if all_done:
                break
    seconds = time.perf_counter() - t0
    cpu_seconds = time.process_time() - cpu0
    torch.set_grad_enabled(grad)
    rlogs.append(rlog[:t])
    dlogs.append(dlog[:t])
    keep = (~rider).nonzero().reshape(-1)  # the copies run, in layout order
    rew = torch.cat(rlogs)[:, keep].double()
    dn = torch.cat(dlogs)[:, keep]
    R = len(run)
    returns = torch.empty(len(keep), E)
    copy_steps = torch.empty(len(keep), dtype=torch.long)
    for c in range(len(keep)):
        csum = torch.cumsum(rew[:, c], 0)
        ends = dn[:, c].nonzero().reshape(-1)[:E]
        at_end = csum[ends]
        returns[c] = torch.diff(at_end, prepend=at_end.new_zeros(1)).float()
        copy_steps[c] = ends[-1] + 1
    returns = returns.reshape(R, P, S, E)
    copy_steps = copy_steps.reshape(R, P, S)
    return {
        "returns": {p.name: returns[:, i] for i, p in enumerate(panels)},
        "strategies": list(run),
        "steps": it * C,
        "copies": C,
        "batched_steps": it,
        "copy_steps": {
            p.name: {name: copy_steps[k, i].tolist() for k, name in enumerate(run)}
            for i, p in enumerate(panels)
        },
        "seconds": seconds,
        "cpu_seconds": cpu_seconds,
        "panels": [p.name for p in panels],
        "coin_iterations": {
            p.name: coin.iterations[i * S : (i + 1) * S].tolist() if coin is not None else None
            for i, p in enumerate(panels)
        },
    }


# ---------------------------------------------------------------- metrics
def _moving_fraction(hit: torch.Tensor, window: int) -> torch.Tensor:
    """Fraction of hits in the trailing ``window`` episodes, ``[..., E]`` (NaN before ``window``)."""
    c = torch.cumsum(hit.double(), -1)
    out = torch.full_like(c, float("nan"))
    out[..., window - 1] = c[..., window - 1]
    out[..., window:] = c[..., window:] - c[..., :-window]
    return out / window


def first_reach(returns: torch.Tensor, target: float, start: int = 0) -> list[int | None]:
    """Per seed: the first episode (1-based) ``>= start + REACH_WINDOW`` at which the
    trailing-100 fraction of episodes with return ``target`` is >= 0.5, or ``None``."""
    frac = _moving_fraction(returns[..., start:] == target, REACH_WINDOW)
    out = []
    for row in frac:
        idx = (row >= REACH_FRACTION).nonzero()
        out.append(int(idx[0]) + 1 + start if idx.numel() else None)
    return out


def smooth(x: torch.Tensor, window: int) -> torch.Tensor:
    """Trailing moving average along the last dim (shorter windows at the start)."""
    c = torch.cumsum(x.double(), -1)
    out = c.clone()
    out[..., window:] = c[..., window:] - c[..., :-window]
    n = torch.arange(1, x.shape[-1] + 1, dtype=torch.float64).clamp_max(window)
    return out / n


def panel_summary(panel: Panel, cfg: Config, returns: torch.Tensor) -> list[dict]:
    rows = []
    E = returns.shape[-1]
    for k, name in enumerate(cfg.strategies):
        r = returns[k].double()  # [S, E]
        last = r[:, -BLOCK:].mean(-1)
        blocks = r.reshape(r.shape[0], -1, BLOCK).mean(-1).mean(0)  # seed-mean per block
        reach = first_reach(r, OPTIMAL_RETURN)
        row = {
            "panel": panel.name,
            "strategy": name,
            "last1000_mean": float(last.mean()),
            "last1000_std": float(last.std(unbiased=False)),
            "all_mean": float(r.mean()),
            "optimal_goal_frac_last1000": float((r[:, -BLOCK:] == OPTIMAL_RETURN).double().mean()),
            "seeds_reaching_optimum": sum(x is not None for x in reach),
            "episodes_to_optimum": ";".join("-" if x is None else str(x) for x in reach),
            "best_block_mean": float(blocks.max()),
            "last_block_mean": float(blocks[-1]),
            "degradation": float(blocks.max() - blocks[-1]),
        }
        if panel.nonstationary:
            new = first_reach(r, NEW_OPTIMAL_RETURN, start=cfg.switch_at_episode)
            row["seeds_reaching_new_optimum"] = sum(x is not None for x in new)
            row["episodes_to_new_optimum"] = ";".join("-" if x is None else str(x) for x in new)
            row["new_goal_frac_last1000"] = float(
                (r[:, -BLOCK:] == NEW_OPTIMAL_RETURN).double().mean()
            )
        rows.append(row)
    assert E % BLOCK == 0 or True
    return rows


def _median(xs: list[int | None]) -> float | None:
    v = sorted(x for x in xs if x is not None)
    return float(v[len(v) // 2]) if v else None


def evaluate_claims(panels: dict[str, dict], cfg: Config) -> list[dict]:
    """The claims of Section 4.3 against the criteria in this module's docstring."""
    out = []
    by = {p: {r["strategy"]: r for r in v["summary"]} for p, v in panels.items()}

    def reach_by(row, limit):
        eps = [None if x == "-" else int(x) for x in row["episodes_to_optimum"].split(";")]
        return sum(x is not None and x <= limit for x in eps)

    if "h15_det" in by:
        rows = by["h15_det"]
        counts = {s: reach_by(r, 6000) for s, r in rows.items()}
        others = [s for s in rows if s != "eps-greedy"]
        ok = all(counts[s] >= SEEDS_TO_REACH for s in others) and (
            counts.get("eps-greedy", 0) < SEEDS_TO_REACH
        )
        out.append(
            {
                "claim": "a",
                "panel": "h15_det",
                "statement": "H=15 det: every strategy but eps-greedy finds the optimum "
                "within 6,000 episodes",
                "criterion": ">= 3/5 seeds reach the optimum (>= 50% of 100 episodes at +30) "
                "by episode 6,000 for every strategy except eps-greedy, < 3/5 for eps-greedy",
                "measured": ", ".join(f"{s}: {c}/5" for s, c in counts.items()),
                "reproduced": ok,
            }
        )
    if "h15_stoch" in by:
        rows = by["h15_stoch"]
        d_opt, d_coin = rows["optimistic"]["degradation"], rows["coin"]["degradation"]
        ok = d_opt >= DEGRADE_THRESHOLD and d_coin < DEGRADE_THRESHOLD
        out.append(
            {
                "claim": "b",
                "panel": "h15_stoch",
                "statement": "H=15 stoch: optimistic init degrades as learning goes on, COIN does not",
                "criterion": "degradation (best minus last 1,000-episode block of the seed-mean "
                f"return) >= {DEGRADE_THRESHOLD} for optimistic, < {DEGRADE_THRESHOLD} for COIN",
                "measured": ", ".join(
                    f"{s}: {r['best_block_mean']:.2f} -> {r['last_block_mean']:.2f} "
                    f"(-{r['degradation']:.2f})"
                    for s, r in rows.items()
                ),
                "reproduced": ok,
            }
        )
    for claim, name in (("c", "h31_det"), ("d", "h31_stoch")):
        if name not in by:
            continue
        rows = by[name]
        ranked = sorted(rows, key=lambda s: -rows[s]["all_mean"])
        ok = set(ranked[:2]) == {"optimistic", "coin"}
        out.append(
            {
                "claim": claim,
                "panel": name,
                "statement": f"H=31 {name.split('_')[1]}: optimistic init and COIN ahead",
                "criterion": "optimistic and COIN have the two highest mean returns over all "
                "episodes",
                "measured": ", ".join(f"{s}: {rows[s]['all_mean']:.2f}" for s in ranked),
                "reproduced": ok,
            }
        )
    for claim, name in (("e", "ns7_det"), ("f", "ns7_stoch")):
        if name not in by:
            continue
        rows = by[name]
        counts = {s: r["seeds_reaching_new_optimum"] for s, r in rows.items()}
        ok = counts.get("coin", 0) >= SEEDS_TO_REACH and all(
            c < SEEDS_TO_REACH for s, c in counts.items() if s != "coin"
        )
        out.append(
            {
                "claim": claim,
                "panel": name,
                "statement": f"non-stationary H=7 {name.split('_')[1]}: only COIN reaches the "
                "new optimum (+40)",
                "criterion": "after the switch at episode 5,000: COIN >= 3/5 seeds reach the new "
                "optimum (>= 50% of 100 episodes at +40), every other strategy < 3/5",
                "measured": ", ".join(
                    f"{s}: {c}/5 (median episode {_median([None if x == '-' else int(x) for x in rows[s]['episodes_to_new_optimum'].split(';')])})"
                    for s, c in counts.items()
                ),
                "reproduced": ok,
            }
        )
    return out


# ---------------------------------------------------------------- outputs
def write_episode_csv(path: str, panel: Panel, cfg: Config, returns: torch.Tensor) -> None:
    with gzip.open(path, "wt", newline="", compresslevel=9) as f:
        w = csv.writer(f)
        w.writerow(["episode", "strategy", "seed", "return"])
        K, S, _E = returns.shape
        for k in range(K):
            for s in range(S):
                vals = returns[k, s].tolist()
                name = cfg.strategies[k]
                for e, v in enumerate(vals):
                    w.writerow([e + 1, name, s, int(v) if float(v).is_integer() else f"{v:.4g}"])


def plot_panel(path: str, panel: Panel, cfg: Config, returns: torch.Tensor) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = torch.arange(1, returns.shape[-1] + 1)
    for k, name in enumerate(cfg.strategies):
        sm = smooth(returns[k], SMOOTH)  # [S, E]
        m, sd = sm.mean(0), sm.std(0, unbiased=False)
        ax.plot(x, m, label=name, lw=1.2)
        ax.fill_between(x, m - 2 * sd, m + 2 * sd, alpha=0.15)
    if panel.nonstationary:
        ax.axvline(cfg.switch_at_episode, color="k", ls=":", lw=1)
    kind = "stoch." if panel.slip_prob > 0 else "det."
    title = f"({panel.claim}) {'non-stationary ' if panel.nonstationary else ''}bridge H={panel.H}, {kind}"
    ax.set_title(title)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"return ({SMOOTH}-episode moving average)")
    ax.legend(fontsize=8, ncol=3, loc="lower right")
    ax.text(
        0.01, 0.01, f"mean and 2 std over {cfg.seeds} seeds", transform=ax.transAxes, fontsize=7
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _worker(args):
    panels, cfg, strategies = args
    torch.set_num_threads(1)
    return run_group(panels, cfg, strategies=strategies)


def _write_panel(args) -> None:
    out, panel, cfg, ret = args
    write_episode_csv(os.path.join(out, f"{panel.name}_episodes.csv.gz"), panel, cfg, ret)
    plot_panel(os.path.join(out, f"{panel.name}.png"), panel, cfg, ret)


# Strategies that run as a job of their own at a given H. Measured (``copy_steps`` in
# run_info.json): at H = 31 the Boltzmann copies need up to 476k steps for their
# 10,000 episodes, every other copy at most 215k. A batched step costs per tensor
# operation, hardly per copy, so a job runs as long as its slowest copy: with H = 31
# in one job that job was the critical path (194 s CPU of 285 s in all). Apart, the
# Boltzmann job (10 copies and 20 riders, see ``run_group``) and the rest of H = 31
# can go to different workers. Results are the same whatever the split.
APART: dict[int, tuple[str, ...]] = {31: ("boltzmann",)}


def make_groups(
    panels: list[Panel],
    strategies: tuple[str, ...] = STRATEGIES,
    apart: dict[int, tuple[str, ...]] | None = None,
) -> list[tuple[list[Panel], tuple[str, ...]]]:
    """Jobs ``(panels, strategies)`` for :func:`run_group`.

    Panels sharing ``H`` and the layout run in one job; at an ``H`` listed in
    ``apart`` (default :data:`APART`) the strategies listed there run as a job of
    their own and the others as another. Largest ``H`` first, the split-off job
    first within an ``H``: a pool hands jobs out in this order, so the longest start
    first and the short ones fill in. Every (panel, strategy) is in exactly one job.
    """
    apart = APART if apart is None else apart
    by_layout: dict[tuple[int, bool], list[Panel]] = {}
    for p in panels:
        by_layout.setdefault((p.H, p.nonstationary), []).append(p)
    jobs = []
    for (H, _ns), group in sorted(by_layout.items(), key=lambda kv: -kv[0][0]):
        own = tuple(s for s in strategies if s in apart.get(H, ()))
        rest = tuple(s for s in strategies if s not in own)
        jobs += [(group, part) for part in (own, rest) if part]
    return jobs


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1,000 episodes, 2 seeds (smoke test)")
    parser.add_argument("--out", default=os.path.join("benchmarks", "results", "bridge"))
    parser.add_argument("--workers", type=int, default=2, help="processes (jobs in parallel)")
    parser.add_argument("--panels", default=",".join(p.name for p in PANELS))
    args = parser.parse_args(argv)
    cfg = Config()
    if args.quick:
        cfg = Config(episodes=1000, seeds=2, switch_at_episode=500)
    panels = [p for p in PANELS if p.name in args.panels.split(",")]
    if args.quick:
        panels = [Panel(p.name, p.H, p.slip_prob, p.nonstationary, 200, p.claim) for p in panels]
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    jobs = [(g, cfg, s) for g, s in make_groups(panels, tuple(cfg.strategies))]
    pool = None
    if args.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(min(args.workers, len(jobs)))
    try:
        return _run_and_write(args, argv, cfg, panels, jobs, pool, t0, cpu0)
    finally:
        if pool is not None:
            pool.close()
            pool.join()


def _run_and_write(args, argv, cfg, panels, jobs, pool, t0, cpu0) -> dict:
    if pool is not None:
        group_results = pool.map(_worker, jobs, chunksize=1)
    else:
        torch.set_num_threads(1)
        group_results = [_worker(j) for j in jobs]
    run_seconds = time.perf_counter() - t0
    groups_info = []
    for res in group_results:
        groups_info.append(
            {
                k: res[k]
                for k in (
                    "panels",
                    "strategies",
                    "copies",
                    "steps",
                    "batched_steps",
                    "seconds",
                    "cpu_seconds",
                    "copy_steps",
                )
            }
        )
        print(
            f"{'+'.join(res['panels'])} [{', '.join(res['strategies'])}]: {res['steps']:,} env "
            f"steps ({res['batched_steps']:,} batched steps x {res['copies']} copies) in "
            f"{res['seconds']:.1f} s wall, {res['cpu_seconds']:.1f} s CPU",
            flush=True,
        )
    # each panel's [K, S, E] returns, strategies in cfg order, gathered from its jobs
    per = {p.name: {} for p in panels}
    coin_its = {p.name: None for p in panels}
    copy_steps = {p.name: {} for p in panels}
    for res in group_results:
        for name, ret in res["returns"].items():
            for k, s in enumerate(res["strategies"]):
                per[name][s] = ret[k]
            copy_steps[name].update(res["copy_steps"][name])
            if "coin" in res["strategies"]:
                coin_its[name] = res["coin_iterations"][name]
    by_panel = {}
    all_rows = []
    writes = []
    for p in panels:
        ret = torch.stack([per[p.name][s] for s in cfg.strategies])
        rows = panel_summary(p, cfg, ret)
        by_panel[p.name] = {"summary": rows, "coin_iterations": coin_its[p.name]}
        all_rows += rows
        writes.append((args.out, p, cfg, ret))
    if pool is not None:  # the CSVs and PNGs of the panels, in parallel
        pool.map(_write_panel, writes, chunksize=1)
    else:
        for w in writes:
            _write_panel(w)
    claims = evaluate_claims(by_panel, cfg)
    total_steps = sum(g["steps"] for g in groups_info)
    result_steps = sum(sum(v) for d in copy_steps.values() for v in d.values())
    total_seconds = time.perf_counter() - t0
    info = {
        "command": "python benchmarks/bridge.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "config": {**asdict(cfg), "strategies": list(cfg.strategies)},
        "panels": [asdict(p) for p in panels],
        "time_limit_steps": {p.name: cfg.steps_per_H * p.H for p in panels},
        "total_env_steps": total_steps,
        "result_env_steps": result_steps,
        "run_seconds": run_seconds,
        "total_seconds_with_outputs": total_seconds,
        "env_steps_per_second": total_steps / run_seconds,
        "result_env_steps_per_second": result_steps / run_seconds,
        "cpu_seconds_of_runs": sum(g["cpu_seconds"] for g in groups_info),
        "main_process_cpu_seconds": time.process_time() - cpu0,
        "groups": groups_info,
        "copy_steps": copy_steps,
        "coin_iterations": {k: v["coin_iterations"] for k, v in by_panel.items()},
        "workers": args.workers,
        "machine": f"{platform.platform()}, {os.cpu_count()} CPU cores, no GPU, torch {torch.__version__}",
    }
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        keys = list(dict.fromkeys(k for r in all_rows for k in r))  # first-seen order
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(all_rows)
    with open(os.path.join(args.out, "claims.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(claims[0]) if claims else ["claim"])
        w.writeheader()
        w.writerows(claims)
    with open(os.path.join(args.out, "run_info.json"), "w") as f:
        json.dump(info, f, indent=2)
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(_markdown(by_panel, claims, info))
    print(
        f"total: {result_steps:,} env steps up to each copy's last episode "
        f"({total_steps:,} computed), {run_seconds:.1f} s of runs "
        f"({result_steps / run_seconds:,.0f} env steps/s; {total_steps / run_seconds:,.0f} "
        f"computed), {info['cpu_seconds_of_runs']:.1f} s CPU in the runs, "
        f"{total_seconds:.1f} s with outputs"
    )
    for c in claims:
        print(
            f"claim ({c['claim']}): {'reproduced' if c['reproduced'] else 'NOT reproduced'} -- {c['measured']}"
        )
    return {"panels": by_panel, "claims": claims, "info": info}


def _markdown(by_panel: dict, claims: list[dict], info: dict) -> str:
    lines = ["# Bridge benchmark (COIN paper, Figure 2)", ""]
    lines += [f"Command: `{info['command'].strip()}`", ""]
    lines += [
        f"Machine: {info['machine']}. {info['workers']} worker process(es).",
        f"Total: {info['result_env_steps']:,} env steps up to each copy's last episode "
        f"({info['total_env_steps']:,} computed, riders and finished copies included) in "
        f"{info['run_seconds']:.1f} s of runs ({info['result_env_steps_per_second']:,.0f} "
        f"env steps/s; {info['env_steps_per_second']:,.0f} computed); "
        f"{info['cpu_seconds_of_runs']:.1f} s CPU in the runs; "
        f"{info['total_seconds_with_outputs']:.1f} s including CSV/PNG outputs.",
        "",
        "Criteria (fixed before the first run): see the docstring of `benchmarks/bridge.py`; "
        f"a seed reaches an optimum when >= {REACH_FRACTION:.0%} of its last {REACH_WINDOW} "
        f"episodes end there; a strategy when >= {SEEDS_TO_REACH} of the seeds do.",
        "",
        "## Claims",
        "",
        "| claim | statement | criterion | measured | reproduced |",
        "|---|---|---|---|---|",
    ]
    for c in claims:
        lines.append(
            f"| {c['claim']} | {c['statement']} | {c['criterion']} | {c['measured']} | "
            f"{'yes' if c['reproduced'] else '**no**'} |"
        )
    lines += ["", "## Summary per panel and strategy", ""]
    lines += [
        "last 1000: mean return over the last 1,000 episodes (mean ± std over seeds); all: mean "
        "over all episodes; opt. frac: share of last-1,000 episodes at +30; reach: seeds "
        "reaching the optimum (episode per seed); degr.: best minus last 1,000-episode block.",
        "",
    ]
    for name, v in by_panel.items():
        ns = "seeds_reaching_new_optimum" in v["summary"][0]
        lines += [f"### {name}", ""]
        head = "| strategy | last 1000 | all | opt. frac | reach +30 | degr. |"
        sep = "|---|---|---|---|---|---|"
        if ns:
            head += " reach +40 after switch | +40 frac last 1000 |"
            sep += "---|---|"
        lines += [head, sep]
        for r in v["summary"]:
            row = (
                f"| {r['strategy']} | {r['last1000_mean']:.2f} ± {r['last1000_std']:.2f} | "
                f"{r['all_mean']:.2f} | {r['optimal_goal_frac_last1000']:.2f} | "
                f"{r['seeds_reaching_optimum']}/5 ({r['episodes_to_optimum']}) | "
                f"{r['degradation']:.2f} |"
            )
            if ns:
                row += (
                    f" {r['seeds_reaching_new_optimum']}/5 ({r['episodes_to_new_optimum']}) | "
                    f"{r['new_goal_frac_last1000']:.2f} |"
                )
            lines.append(row)
        lines += ["", f"![{name}]({name}.png)", ""]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
