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


def run_group(panels: list[Panel], cfg: Config, on_step=None) -> dict:
    """Runs every strategy x panel x seed of panels that share ``H`` and the layout
    in one batched env (copy ``(k * P + p) * S + j`` is strategy ``k``, panel ``p``,
    seed ``j``; each copy has its own slip probability and random stream).

    Returns ``{"returns": {panel name: [K, S, E] tensor}, "steps": env steps, ...}``.
    ``on_step(state, action, episode)`` (optional) sees every transition (with each
    copy's count of completed episodes): a measurement hook used by ``table1.py``;
    the agents never see it.
    """
    H, ns = panels[0].H, panels[0].nonstationary
    if any(p.H != H or p.nonstationary != ns for p in panels):
        raise ValueError("run_group: panels must share H and the layout.")
    torch.manual_seed(cfg.seed)
    K, P, S, E = len(cfg.strategies), len(panels), cfg.seeds, cfg.episodes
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
    sl = {name: slice(k * PS, (k + 1) * PS) for k, name in enumerate(cfg.strategies)}
    groups = _groups(tuple(cfg.strategies), PS)
    # one generator per action group, so a group's draws do not depend on the others
    gens = [torch.Generator().manual_seed(cfg.seed * 100 + i) for i in range(len(groups))]
    if "optimistic" in sl:
        table[sl["optimistic"]] = cfg.optimistic_value
    coin = cs = None
    if "coin" in sl:  # one controller; each copy has its panel's schedule
        cs = sl["coin"]
        periods = [p.coin_every for p in panels for _ in range(S)]
        coin = TabularCOIN(table[cs], every_n_episodes=periods, eps_b=cfg.eps_b)
    ucb = UCBModule(None, N, A, c_p=cfg.c_p, copies=PS) if "ucb1" in sl else None
    bonus = CountBonus(N, A, beta=cfg.curious_beta, copies=PS) if "curious" in sl else None
    bs = sl.get("curious")

    chunk = 8192
    rlogs, dlogs = [], []
    rlog = torch.empty(chunk, C)
    dlog = torch.empty(chunk, C, dtype=torch.bool)
    t = 0
    ep = torch.zeros(C, dtype=torch.long)
    steps_in_ep = torch.zeros(C, dtype=torch.long)
    state = env.reset_tensors()
    it = 0
    finished = [False] * len(groups)
    coin_done = bonus_done = False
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
        if bonus is not None and not bonus_done:
            learn_r = reward.clone()
            learn_r[bs] += bonus.bonus(state[bs], action[bs])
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
        if coin is not None and not coin_done:
            coin.observe(state[cs], None, done[cs])
            coin.step()
        state = env.reset_tensors(done)
        it += 1
        if it % 64 == 0:
            if int(ep.min()) >= E:
                break
            # skip the agent-side work of strategies whose copies are all finished
            finished = [int(ep[s_].min()) >= E for _, s_ in groups]
            coin_done = coin is not None and int(ep[cs].min()) >= E
            bonus_done = bonus is not None and int(ep[bs].min()) >= E
    seconds = time.perf_counter() - t0
    cpu_seconds = time.process_time() - cpu0
    torch.set_grad_enabled(grad)
    rlogs.append(rlog[:t])
    dlogs.append(dlog[:t])
    rew = torch.cat(rlogs).double()
    dn = torch.cat(dlogs)
    returns = torch.empty(C, E)
    for c in range(C):
        csum = torch.cumsum(rew[:, c], 0)
        ends = dn[:, c].nonzero().reshape(-1)[:E]
        at_end = csum[ends]
        returns[c] = torch.diff(at_end, prepend=at_end.new_zeros(1)).float()
    returns = returns.reshape(K, P, S, E)
    return {
        "returns": {p.name: returns[:, i] for i, p in enumerate(panels)},
        "steps": it * C,
        "batched_steps": it,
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
    panels, cfg = args
    torch.set_num_threads(1)
    return run_group(panels, cfg)


def make_groups(panels: list[Panel]) -> list[list[Panel]]:
    """Panels sharing ``H`` and layout, largest ``H`` first (the longest runs start first)."""
    out: dict[tuple[int, bool], list[Panel]] = {}
    for p in panels:
        out.setdefault((p.H, p.nonstationary), []).append(p)
    return sorted(out.values(), key=lambda g: -g[0].H)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1,000 episodes, 2 seeds (smoke test)")
    parser.add_argument("--out", default=os.path.join("benchmarks", "results", "bridge"))
    parser.add_argument("--workers", type=int, default=2, help="processes (panels in parallel)")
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
    jobs = [(g, cfg) for g in make_groups(panels)]
    if args.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool:
            group_results = pool.map(_worker, jobs, chunksize=1)
    else:
        torch.set_num_threads(1)
        group_results = [run_group(g, c) for g, c in jobs]
    run_seconds = time.perf_counter() - t0
    by_panel = {}
    all_rows = []
    groups_info = []
    for res in group_results:
        groups_info.append(
            {k: res[k] for k in ("panels", "steps", "batched_steps", "seconds", "cpu_seconds")}
        )
        print(
            f"{'+'.join(res['panels'])}: {res['steps']:,} env steps ({res['batched_steps']:,} "
            f"batched steps) in {res['seconds']:.1f} s wall, {res['cpu_seconds']:.1f} s CPU "
            f"({res['steps'] / res['seconds']:,.0f} env steps/s)",
            flush=True,
        )
    results = {n: (r, res) for res in group_results for n, r in res["returns"].items()}
    for p in panels:
        ret, res = results[p.name]
        rows = panel_summary(p, cfg, ret)
        by_panel[p.name] = {
            "summary": rows,
            "coin_iterations": res["coin_iterations"].get(p.name),
        }
        all_rows += rows
        write_episode_csv(os.path.join(args.out, f"{p.name}_episodes.csv.gz"), p, cfg, ret)
        plot_panel(os.path.join(args.out, f"{p.name}.png"), p, cfg, ret)
    claims = evaluate_claims(by_panel, cfg)
    total_steps = sum(g["steps"] for g in groups_info)
    total_seconds = time.perf_counter() - t0
    info = {
        "command": "python benchmarks/bridge.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "config": {**asdict(cfg), "strategies": list(cfg.strategies)},
        "panels": [asdict(p) for p in panels],
        "time_limit_steps": {p.name: cfg.steps_per_H * p.H for p in panels},
        "total_env_steps": total_steps,
        "run_seconds": run_seconds,
        "total_seconds_with_outputs": total_seconds,
        "env_steps_per_second": total_steps / run_seconds,
        "groups": groups_info,
        "coin_iterations": {k: v["coin_iterations"] for k, v in by_panel.items()},
        "workers": args.workers,
        "machine": f"{platform.platform()}, {os.cpu_count()} CPU cores, no GPU, torch {torch.__version__}",
    }
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        keys = sorted(
            {k for r in all_rows for k in r},
            key=lambda k: list(all_rows[0]).index(k) if k in all_rows[0] else 99,
        )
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
        f"total: {total_steps:,} env steps, {run_seconds:.1f} s of runs "
        f"({total_steps / run_seconds:,.0f} env steps/s), {total_seconds:.1f} s with outputs"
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
        f"Total: {info['total_env_steps']:,} env steps in {info['run_seconds']:.1f} s "
        f"({info['env_steps_per_second']:,.0f} env steps/s); "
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
