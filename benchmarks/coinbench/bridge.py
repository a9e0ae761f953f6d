"""Figure 2 of the COIN paper, measured: tabular exploration strategies on the bridge.

Run ``python benchmarks/bridge.py [--quick] [--out DIR] [--workers N] [--panels ...]`` from
a checkout of the repository. This module runs the panels; :mod:`coinbench.bridge_report`
measures and writes them, :mod:`coinbench.bridge_cli` is the command line.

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

import math
import time
from dataclasses import dataclass, field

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


def _worker(args):
    panels, cfg, strategies = args
    torch.set_num_threads(1)
    return run_group(panels, cfg, strategies=strategies)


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
