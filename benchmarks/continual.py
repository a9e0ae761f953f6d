"""Continual optimism where only exploration decides: greedy DQN, paired seeds, survival endpoints.

Every arm trains the same DQN (TorchRL ``QValueActor`` MLP, ``SoftUpdate``, Adam,
``ReplayBuffer(LazyTensorStorage)`` with the arm's ``RewardOffset`` as its sample-time
transform) and acts **greedily** from the first step (no epsilon: dithering cannot
explain a discovery). Arms differ only in the offset, the COIN controller and the loss;
within a comparison the loss is the same (each arm names its ``loss``).

Tasks (``--task``):

* ``nonstationary``: the bridge H=7 whose layout changes half-way (a path from the bridge
  down to a new +40 goal opens at step 15,000 of 30,000); the endpoint is the first
  training episode at the new goal, and whether the last two greedy evaluations reach it;
* ``bridge11``: the stationary bridge H=11 (the start nearer the +10 end); the endpoint
  is the first training episode at the +30 goal;
* ``mountaincar``: MountainCar-v0, 120,000 steps; the endpoint is the first episode that
  reaches the flag, and the final greedy evaluation (10 episodes).

Each run writes one JSON (``DIR/runs/<task>__<arm>__seed<N>.json``) when it ends, with
``"reached_new_optimum"`` (nonstationary) or ``"reached_optimum"``, ``"first_optimal_step"``,
``"iterations"``, the COIN iterations, the greedy evaluations, the optimism gap on a fixed
probe set (every ``optimism_every`` updates after each iteration: the best untaken
action's value minus the reference greedy action's, and the share of probe states whose
greedy action changed), and on the bridge the new state-action pairs per 1,000 steps.
A run whose JSON exists is skipped (resumable).

    python benchmarks/continual.py --task nonstationary --arm coin --seed 0 --out DIR
    python benchmarks/continual.py --task nonstationary --arm coin no-iterations --seed 0 1 --out DIR
    python benchmarks/continual.py summary DIR
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

from coinbench.coin_spec import dual_coin_kwargs
from coinbench.provenance import code_commit

# ---------------------------------------------------------------- tasks
TASKS: dict[str, dict[str, Any]] = {
    "nonstationary": dict(
        env="bridge",
        H=7,
        switch_fraction=0.5,
        max_steps=25,
        total_steps=30_000,
        hidden=(64, 64),
        batch_size=64,
        buffer_size=10_000,  # FIFO: the old layout's falls leave the buffer
        learning_starts=1_000,
        optimum=40.0,
        eval_points=20,
        eval_episodes=1,
    ),
    "bridge11": dict(
        env="bridge",
        H=11,
        switch_fraction=None,
        max_steps=40,
        total_steps=30_000,
        hidden=(64, 64),
        batch_size=64,
        buffer_size=30_000,
        learning_starts=1_000,
        optimum=30.0,
        eval_points=20,
        eval_episodes=1,
    ),
    "mountaincar": dict(
        env="MountainCar-v0",
        max_steps=200,
        total_steps=120_000,
        hidden=(256, 256),  # the reference code's network
        batch_size=32,
        buffer_size=120_000,
        learning_starts=1_000,
        optimum=-120.0,  # the final greedy evaluation mean that counts as solved
        eval_points=12,
        eval_episodes=10,
    ),
}
COMMON: dict[str, Any] = dict(gamma=0.99, lr=1e-3, tau=0.005, num_threads=1, optimism_every=250)

# ---------------------------------------------------------------- arms
# loss: "dqn" (TorchRL's DQNLoss), "all-action" (AllActionDQNLoss: untaken actions held at
# the target network), "snapshot" (SnapshotAnchorDQNLoss: held at a snapshot frozen at each
# COIN iteration), "snapshot-released" (the same, the snapshot released towards the online
# network at the target network's rate; before the first snapshot it anchors at the target
# network, as "all-action"). offset: RewardOffset keyword arguments (gamma added). coin: None
# (a constant offset) or DualCOIN keyword arguments with the trigger as
# {"class": ..., "args": {...}} from torchrl_coin.coin, or "never" (the controller runs and
# measures, and never fires). at_iteration: what the loss does at each iteration:
# "snapshot" (take the snapshot) or "shift" (take it, then move every value to the
# iteration's fixed point at once: SnapshotAnchorDQNLoss.shift_at_iteration).
_COIN: dict[str, Any] = dict(
    trigger={"class": "GreedyTDTrigger", "args": {"threshold": 0.05, "patience": 3}},
    bonus_rule="paper",
    eps_b=0.1,
    initial_fraction=None,
    start_basis=None,
    start_floor=None,
    scale_basis="reward",
)
_NEVER = {**_COIN, "trigger": "never"}
_SCHEDULE = {
    **_COIN,
    "trigger": {"class": "ScheduleTrigger", "args": {"every": 3000, "unit": "steps"}},
}
_CLOSED = dict(terminal="closed-form")
_ABSORBING = dict(terminal="absorbing")
_SHIFT = dict(loss="snapshot-released", offset=_CLOSED, at_iteration="shift")
ARMS: dict[str, dict[str, Any]] = {
    # the proposed continual configuration: Definition 5 on the online network's residual
    # along fresh greedy behaviour, the paper's dual bonus, the closed-form terminal value;
    # at each iteration every value is moved to the new fixed point at once (Lemma 2) and
    # the untaken actions are held at the pre-iteration snapshot, released at the target
    # network's rate
    "coin": dict(**_SHIFT, coin=_COIN),
    "no-iterations": dict(**_SHIFT, coin=_NEVER),
    "schedule": dict(**_SHIFT, coin=_SCHEDULE),
    "reward-shift": dict(loss="snapshot-released", offset=dict(offset=0.5), coin=None),
    # other mechanisms with the same trigger and bonus: untaken actions held at the target
    # network (a learned absorbing terminal value, no shift); held at a frozen snapshot
    "coin-target-anchor": dict(loss="all-action", offset=_ABSORBING, coin=_COIN),
    # the shift with a frozen snapshot that does not hold the action greedy now
    "coin-free-greedy": dict(
        loss="snapshot-free-greedy", offset=_CLOSED, coin=_COIN, at_iteration="shift"
    ),
    "coin-snapshot": dict(loss="snapshot", offset=_CLOSED, coin=_COIN, at_iteration="snapshot"),
    # TorchRL's DQNLoss with the paper's dual iteration (no anchor, no shift), and its baselines
    "coin-dqn": dict(loss="dqn", offset=_CLOSED, coin=_COIN),
    "no-iterations-dqn": dict(loss="dqn", offset=_CLOSED, coin=_NEVER),
    "reward-shift-dqn": dict(loss="dqn", offset=dict(offset=0.5), coin=None),
    # DQNLoss with the paper's dual iteration and a terminal value that lags a raised offset
    # as the values along a loop do (the learned absorbing value, the target network's
    # rate), so that an iteration lowers endings and loops alike; and its baseline
    "coin-dqn-absorbing": dict(loss="dqn", offset=_ABSORBING, coin=_COIN),
    "no-iterations-dqn-absorbing": dict(loss="dqn", offset=_ABSORBING, coin=_NEVER),
    # the same with iterations on a fixed schedule (every 3,000 env steps) instead of the
    # trigger: whether iterations as such change the outcome where the trigger rarely fires
    "schedule-dqn-absorbing": dict(loss="dqn", offset=_ABSORBING, coin=_SCHEDULE),
}


def git_commit() -> dict[str, Any]:
    return code_commit("torchrl_coin", "benchmarks/continual.py")


def _build_trigger(spec: Any) -> Any:
    import torchrl_coin.coin as coin_mod

    if spec == "never":
        t = coin_mod.GreedyTDTrigger(threshold=0.05, patience=3)
        t.ready = lambda value_scale=None: False  # measures, never fires
        return t
    if isinstance(spec, dict):
        cls = getattr(coin_mod, spec["class"])
        return cls(**spec.get("args", {}))
    return spec


def _make_env(task: dict[str, Any], seed: int, *, evaluation: bool = False) -> Any:
    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

    if task["env"] == "bridge":
        from torchrl_coin.envs import BridgeEnv, StepSwitchBridgeEnv

        if evaluation:
            base = BridgeEnv(task["H"], seed=seed + 10_000)
        elif task["switch_fraction"] is not None:
            switch_at = round(task["switch_fraction"] * task["total_steps"])
            base = StepSwitchBridgeEnv(task["H"], switch_at_step=switch_at, seed=seed)
        else:
            base = BridgeEnv(task["H"], seed=seed)
        return TransformedEnv(base, Compose(StepCounter(task["max_steps"]), RewardSum()))
    from torchrl.envs import GymEnv

    env = TransformedEnv(GymEnv(task["env"]), Compose(StepCounter(task["max_steps"]), RewardSum()))
    env.set_seed(seed + (10_000 if evaluation else 0))
    return env


def _make_loss(kind: str, qnet: Any, spec: Any, tau: float) -> Any:
    from torchrl.objectives import DQNLoss

    from torchrl_coin.objectives import AllActionDQNLoss, SnapshotAnchorDQNLoss

    if kind == "dqn":
        return DQNLoss(qnet, action_space=spec, delay_value=True)
    if kind == "all-action":
        return AllActionDQNLoss(qnet, action_space=spec, delay_value=True)
    if kind == "snapshot":
        return SnapshotAnchorDQNLoss(qnet, action_space=spec, delay_value=True)
    if kind == "snapshot-free-greedy":
        return SnapshotAnchorDQNLoss(qnet, action_space=spec, delay_value=True, free_greedy=True)
    if kind == "snapshot-released":
        return SnapshotAnchorDQNLoss(qnet, action_space=spec, delay_value=True, release=tau)
    raise KeyError(f"continual: unknown loss {kind!r}; use dqn, all-action or snapshot")


# ---------------------------------------------------------------- one run
def run_one(
    task_name: str,
    arm: str,
    seed: int,
    code: dict[str, Any] | None = None,
    total_steps: int | None = None,
) -> dict:
    import torch
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.modules import MLP, QValueActor
    from torchrl.objectives import SoftUpdate

    from torchrl_coin import DualCOIN, RewardOffset
    from torchrl_coin.coin import OptimismGap
    from torchrl_coin.experimental import AbsorbingRewardOffset

    task = {**COMMON, **TASKS[task_name]}
    if total_steps is not None:  # smaller budgets for tests
        task["total_steps"] = int(total_steps)
    spec = ARMS[arm]
    torch.set_num_threads(task["num_threads"])
    torch.manual_seed(seed)
    total = task["total_steps"]
    env = _make_env(task, seed)
    eval_env = _make_env(task, seed, evaluation=True)
    bridge = task["env"] == "bridge"
    base = env.base_env
    n_obs = base.num_cells if bridge else env.observation_spec["observation"].shape[-1]
    n_act = env.action_spec.space.n
    qnet = QValueActor(
        MLP(in_features=n_obs, out_features=n_act, num_cells=list(task["hidden"])),
        in_keys=["observation"],
        spec=env.action_spec,
    )
    gamma = task["gamma"]
    okw = {"terminal": "plain", **spec["offset"]}  # an arm without a terminal mode: plain
    if okw["terminal"] != "plain":
        okw["gamma"] = gamma
    if okw["terminal"] == "absorbing":
        okw["absorbing_tau"] = task["tau"]  # the target network's lag
        offset = AbsorbingRewardOffset(**okw)
    else:
        offset = RewardOffset(**okw)
    rb = ReplayBuffer(
        storage=LazyTensorStorage(task["buffer_size"]),
        batch_size=task["batch_size"],
        transform=offset,
    )
    loss = _make_loss(spec["loss"], qnet, env.action_spec, task["tau"])
    loss.make_value_estimator(gamma=gamma)
    updater = SoftUpdate(loss, tau=task["tau"])
    optim = torch.optim.Adam(loss.parameters(), lr=task["lr"])
    coin = None
    if spec["coin"] is not None:
        ckw = dict(spec["coin"])
        ckw["trigger"] = _build_trigger(ckw["trigger"])
        ckw = dual_coin_kwargs(
            ckw, gamma=gamma, horizon=task["max_steps"], offset=float(offset.offset)
        )
        coin = DualCOIN(offset, qnet, rb, gamma=gamma, loss_module=loss, **ckw)
        at_iteration = spec.get("at_iteration")
        if at_iteration == "snapshot":
            coin.register_iteration_hook(lambda bonus: loss.take_snapshot())
        elif at_iteration == "shift":
            coin.register_iteration_hook(loss.shift_at_iteration)
        elif at_iteration is not None:
            raise KeyError(f"continual: unknown at_iteration {at_iteration!r}")

    # the harness's optimism probe: a fixed set of visited states, re-marked at each iteration
    gap = OptimismGap()
    probe_states = None
    optimism: list[list[float]] = []  # [update, gap (value units), greedy_changed, unit]
    marks: list[int] = []  # the updates at which the reference was marked

    def probe_q() -> torch.Tensor:
        with torch.no_grad():
            return qnet(probe_states.clone())["action_value"]

    pairs: set[tuple[int, int]] = set()
    new_pairs: list[int] = []
    window_new = 0
    switch_at = (
        round(task["switch_fraction"] * total) if bridge and task["switch_fraction"] else None
    )
    eval_every = total // task["eval_points"]

    def evaluate() -> float:
        if switch_at is not None and base.switched and not bool(eval_env.base_env.layout_changed):
            eval_env.base_env.switch_layout()
        rets = []
        for _ in range(task["eval_episodes"]):
            with torch.no_grad():
                ro = eval_env.rollout(task["max_steps"], qnet, break_when_any_done=True)
            rets.append(float(ro["next", "reward"].sum()))
        return sum(rets) / len(rets)

    keep = [
        "observation",
        "action",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
        ("next", "episode_reward"),
    ]
    episodes: list[list[float]] = []
    evals: list[list[float]] = []
    t0 = time.time()
    td = env.reset()
    updates = 0
    for step in range(total):
        with torch.no_grad():
            td = qnet(td)
        if bridge:
            pair = state_action(td)
            if pair not in pairs:
                pairs.add(pair)
                window_new += 1
        td, td_next = env.step_and_maybe_reset(td)
        tr = td.select(*keep, strict=False).unsqueeze(0)
        rb.extend(tr)
        if coin is not None:
            coin.observe(tr)
        if bool(td["next", "done"]):
            episodes.append([step + 1, round(float(td["next", "episode_reward"]), 3)])
        if step + 1 >= task["learning_starts"]:
            sample = rb.sample()
            out = loss(sample)
            optim.zero_grad()
            out["loss"].backward()
            optim.step()
            updater.step()
            updates += 1
            if coin is not None:
                coin.observe_loss(sample)
            if probe_states is not None and updates % task["optimism_every"] == 0:
                m = gap.measure(probe_q())
                optimism.append(
                    [updates, m["optimism_gap"] * gap.unit, m["greedy_changed"], gap.unit]
                )
        if coin is not None:
            n_before = coin.iterations
            coin.step()
            if coin.iterations > n_before:  # mark the probe set's greedy actions now
                if probe_states is None:
                    probe_states = rb.storage[
                        torch.randint(
                            len(rb), (256,), generator=torch.Generator().manual_seed(seed)
                        )
                    ].select("observation")
                gap.mark(probe_q(), coin.coin.last_bonus / (1.0 - gamma))
                marks.append(updates)
        elif switch_at is not None and step + 1 == switch_at and len(rb):
            # arms without iterations: the reference is the greedy policy at the switch,
            # in value units (no bonus to scale by)
            probe_states = rb.storage[
                torch.randint(len(rb), (256,), generator=torch.Generator().manual_seed(seed))
            ].select("observation")
            gap.mark(probe_q(), 1.0)
            marks.append(updates)
        td = td_next
        if (step + 1) % 1000 == 0 and bridge:
            new_pairs.append(window_new)
            window_new = 0
        if (step + 1) % eval_every == 0:
            evals.append([step + 1, evaluate()])
    wall = time.time() - t0

    # endpoints
    opt = task["optimum"]
    if task_name == "mountaincar":
        flags = [e[0] for e in episodes if e[1] > -200]
        first = flags[0] if flags else None
        final_eval = evals[-1][1]
        reached = final_eval >= opt
    else:
        start = switch_at or 0
        hits = [e[0] for e in episodes if e[0] > start and e[1] >= opt - 1]
        first = hits[0] if hits else None
        final_eval = sum(e[1] for e in evals[-2:]) / 2
        reached = final_eval >= opt - 1
    iterations = [list(h) for h in coin.history] if coin is not None else []
    result = dict(
        task=task_name,
        arm=arm,
        spec=spec,
        seed=seed,
        settings=task,
        first_optimal_step=first,
        first_optimal_after=None if first is None else first - (switch_at or 0),
        final_eval=final_eval,
        iterations=len(iterations),
        iterations_after_switch=sum(1 for it in iterations if switch_at and it[0] > switch_at),
        coin_iterations=iterations,
        final_offset=float(offset.offset),
        evals=evals,
        episodes=episodes,
        optimism=optimism,
        optimism_marks=marks,
        switch_update=None
        if switch_at is None
        else max(0, switch_at - task["learning_starts"] + 1),
        new_pairs_per_1000=new_pairs,
        pairs_seen=len(pairs),
        coin_metrics=coin.metrics() if coin is not None else {},
        switch_at_step=switch_at,
        wall_s=wall,
        **(code if code is not None else git_commit()),
        torch=torch.__version__,
        torchrl=__import__("torchrl").__version__,
        python=platform.python_version(),
        host=platform.node(),
    )
    result["reached_new_optimum" if task_name == "nonstationary" else "reached_optimum"] = reached
    return result


def state_action(td: Any) -> tuple[int, int]:
    """The (state, action) pair of a bridge step, for integer or one-hot actions."""
    action = td["action"]
    a = int(action.argmax()) if action.ndim and action.shape[-1] > 1 else int(action.reshape(()))
    return int(td["state"]), a


def run_path(out: Path, task: str, arm: str, seed: int) -> Path:
    return out / "runs" / f"{task}__{arm}__seed{seed}.json"


def cmd_run(args: argparse.Namespace) -> None:
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for a in args.arm:
        if a not in ARMS:
            raise SystemExit(f"continual: unknown arm {a!r}; known: {sorted(ARMS)}")
    code = git_commit()
    print(f"results in {out}; code {code}", flush=True)
    for seed in args.seed:  # seed-major: a partial sweep still pairs the arms
        for arm in args.arm:
            path = run_path(out, args.task, arm, seed)
            if path.exists():
                print(f"skip {path.name} (exists)", flush=True)
                continue
            res = run_one(args.task, arm, seed, code, args.total_steps)
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(res))
            os.replace(tmp, path)
            key = "reached_new_optimum" if args.task == "nonstationary" else "reached_optimum"
            print(
                f"{args.task} {arm} seed {seed}: {key}={res[key]} first={res['first_optimal_step']} "
                f"iterations={res['iterations']} offset={res['final_offset']:.2f} "
                f"final_eval={res['final_eval']:.1f} {res['wall_s']:.0f}s",
                flush=True,
            )


# ---------------------------------------------------------------- summary
def load_runs(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]


def optimism_window(run: dict, lo: int, hi: int) -> tuple[float, float]:
    """Mean greedy-changed share and mean gap (in units of the mark's unit) over the
    measurements from ``lo`` to ``hi`` updates after the run's first mark after the
    switch (the first mark, on a task without a switch), up to the next mark."""
    start = run.get("switch_update") or 0
    marks = [m for m in run["optimism_marks"] if m >= start]
    if not marks:
        return math.nan, math.nan
    m0 = marks[0]
    end = marks[1] if len(marks) > 1 else math.inf
    rows = [r for r in run["optimism"] if m0 + lo < r[0] <= min(m0 + hi, end)]
    if not rows:
        return math.nan, math.nan
    return (
        sum(r[2] for r in rows) / len(rows),
        sum(r[1] / r[3] for r in rows) / len(rows),
    )


#: which comparisons the summary makes: each candidate against the baselines of its loss
COMPARISONS: dict[str, list[str]] = {
    "coin": ["no-iterations", "reward-shift", "schedule"],
    "coin-target-anchor": ["no-iterations", "reward-shift"],
    "coin-snapshot": ["no-iterations", "reward-shift"],
    "schedule": ["no-iterations"],
    "coin-dqn": ["no-iterations-dqn", "reward-shift-dqn"],
    "coin-dqn-absorbing": ["no-iterations-dqn-absorbing", "reward-shift-dqn"],
    "schedule-dqn-absorbing": ["no-iterations-dqn-absorbing", "reward-shift-dqn"],
}


def escape_after_first_iteration(cand: dict, base: dict) -> tuple[bool, ...] | None:
    """For a seed whose greedy evaluation was at +10 (the bridge's suboptimal goal) when
    ``cand``'s first iteration fired: whether the next evaluation of each run is at +30,
    and whether each is at +30 at the last evaluation before the switch (the end, on a
    task without one). ``None`` for other seeds."""
    if not cand["coin_iterations"]:
        return None
    first = cand["coin_iterations"][0][0]
    end = cand.get("switch_at_step") or cand["settings"]["total_steps"]
    before = [e[1] for e in cand["evals"] if e[0] <= first]
    if not before or before[-1] != 10.0:
        return None

    def next_and_end(run: dict) -> tuple[bool, bool]:
        after = [e[1] for e in run["evals"] if first < e[0] <= end]
        return bool(after) and after[0] >= 29.0, bool(after) and after[-1] >= 29.0

    (cn, ce), (bn, be) = next_and_end(cand), next_and_end(base)
    return cn, bn, ce, be


def _key(task: str) -> str:
    return "reached_new_optimum" if task == "nonstationary" else "reached_optimum"


def _budget(run: dict) -> int:
    return run["settings"]["total_steps"] - (run.get("switch_at_step") or 0)


def summarize(runs: list[dict]) -> str:
    """The summary's Markdown: per arm, then each candidate against its baselines on the
    seeds both have (paired)."""
    import sys as _sys

    _sys.path.insert(0, str(Path(__file__).resolve().parent))
    from coinbench.survival import (
        kaplan_meier,
        logrank,
        paired_mean_diff_ci,
        paired_share_diff_ci,
    )

    groups: dict[tuple[str, str], dict[int, dict]] = {}
    for r in runs:
        groups.setdefault((r["task"], r["arm"]), {})[r["seed"]] = r
    order = list(ARMS)
    lines = [
        "| task | arm | seeds | at the optimum at the end | found in training (share by the end, KM) | "
        "first optimal episode, steps after the switch / start (per seed) | iterations per seed | "
        "greedy changed / gap, 0-1k updates after the mark | same, 1k-5k |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (task, arm), by_seed in sorted(
        groups.items(),
        key=lambda kv: (kv[0][0], order.index(kv[0][1]) if kv[0][1] in order else 99),
    ):
        rs = [by_seed[k] for k in sorted(by_seed)]
        n_ok = sum(bool(r[_key(task)]) for r in rs)
        firsts = [r["first_optimal_after"] for r in rs]
        km = kaplan_meier(firsts, _budget(rs[0]))
        found = km[-1][1] if km else 0.0

        def fmt(pairs: list[tuple[float, float]]) -> str:
            ok = [p for p in pairs if math.isfinite(p[0])]
            if not ok:
                return "-"
            changed = sum(p[0] for p in ok) / len(ok)
            g = sum(p[1] for p in ok) / len(ok)
            return f"{changed:.2f} / {g:+.2f} (n={len(ok)})"

        lines.append(
            f"| {task} | {arm} | {len(rs)} | {n_ok}/{len(rs)} | {found:.2f} | "
            + " ".join("-" if f is None else str(f) for f in firsts)
            + " | "
            + " ".join(str(r["iterations"]) for r in rs)
            + f" | {fmt([optimism_window(r, 0, 1000) for r in rs])}"
            + f" | {fmt([optimism_window(r, 1000, 5000) for r in rs])} |"
        )
    lines += [
        "",
        "Paired comparisons (the seeds both arms have): the difference in the share at the "
        "optimum at the end with a 95% bootstrap CI over seeds, and the log-rank test of the "
        "time to the first optimal episode (censored at the budget).",
        "",
        "| task | candidate | baseline | seeds | share at the end: candidate - baseline [95% CI] | "
        "log-rank chi2, p |",
        "|---|---|---|---|---|---|",
    ]
    tasks = sorted({t for t, _ in groups})
    for task in tasks:
        for cand, bases in COMPARISONS.items():
            for base in bases:
                a, b = groups.get((task, cand)), groups.get((task, base))
                if not a or not b:
                    continue
                seeds = sorted(set(a) & set(b))
                if not seeds:
                    continue
                est, lo, hi = paired_share_diff_ci(
                    [bool(a[k][_key(task)]) for k in seeds], [bool(b[k][_key(task)]) for k in seeds]
                )
                budget = _budget(a[seeds[0]])
                chi2, p = logrank(
                    [a[k]["first_optimal_after"] for k in seeds],
                    [b[k]["first_optimal_after"] for k in seeds],
                    budget,
                )
                lines.append(
                    f"| {task} | {cand} | {base} | {len(seeds)} | {est:+.2f} [{lo:+.2f}, {hi:+.2f}] | "
                    f"{chi2:.2f}, {p:.3f} |"
                )
    if any(task == "mountaincar" for task in tasks):
        lines += [
            "",
            "MountainCar-v0: the flag (a training episode with return above -200) and the "
            "final greedy evaluation (mean return of 10 episodes), per arm; then each "
            "candidate against its baselines, the paired difference in final greedy "
            "evaluation (candidate - baseline) with a 95% bootstrap CI over seeds.",
            "",
            "| arm | seeds | flag reached | final greedy evaluation: mean (per seed) | "
            "iterations: mean (per seed) |",
            "|---|---|---|---|---|",
        ]
        for arm in sorted(
            (a for t, a in groups if t == "mountaincar"),
            key=lambda a: order.index(a) if a in order else 99,
        ):
            rs = [groups[("mountaincar", arm)][k] for k in sorted(groups[("mountaincar", arm)])]
            finals = [r["final_eval"] for r in rs]
            its = [r["iterations"] for r in rs]
            lines.append(
                f"| {arm} | {len(rs)} | {sum(r['first_optimal_step'] is not None for r in rs)}"
                f"/{len(rs)} | {sum(finals) / len(finals):.1f} ("
                + " ".join(f"{f:.1f}" for f in finals)
                + f") | {sum(its) / len(its):.1f} ("
                + " ".join(map(str, its))
                + ") |"
            )
        lines += [
            "",
            "| candidate | baseline | seeds | final evaluation: candidate - baseline [95% CI] |",
            "|---|---|---|---|",
        ]
        for cand, bases in COMPARISONS.items():
            for base in bases:
                a, b = groups.get(("mountaincar", cand)), groups.get(("mountaincar", base))
                if not a or not b:
                    continue
                seeds = sorted(set(a) & set(b))
                est, lo, hi = paired_mean_diff_ci(
                    [a[k]["final_eval"] for k in seeds], [b[k]["final_eval"] for k in seeds]
                )
                lines.append(
                    f"| {cand} | {base} | {len(seeds)} | {est:+.1f} [{lo:+.1f}, {hi:+.1f}] |"
                )
    lines += [
        "",
        "Paired at the first iteration: the seeds whose greedy policy was at the suboptimal "
        "+10 goal when the candidate's first iteration fired (before it, the candidate and "
        "its no-iterations baseline are the same run: same seed, same parts), the next "
        "greedy evaluation of each and the last one before the switch.",
        "",
        "| task | candidate | baseline | seeds at +10 | next evaluation at +30: candidate, baseline | "
        "at +30 at the switch: candidate, baseline |",
        "|---|---|---|---|---|---|",
    ]
    for task in tasks:
        for cand, bases in COMPARISONS.items():
            for base in bases:
                a, b = groups.get((task, cand)), groups.get((task, base))
                if not a or not b or not base.startswith("no-iterations"):
                    continue
                rows = [escape_after_first_iteration(a[k], b[k]) for k in sorted(set(a) & set(b))]
                rows = [r for r in rows if r is not None]
                if not rows:
                    continue
                lines.append(
                    f"| {task} | {cand} | {base} | {len(rows)} | "
                    f"{sum(r[0] for r in rows)}, {sum(r[1] for r in rows)} | "
                    f"{sum(r[2] for r in rows)}, {sum(r[3] for r in rows)} |"
                )
    lines += [
        "",
        "When the trigger fired: per seed, the env step of the first iteration and the greedy "
        "evaluations before it (every 1,500 steps), the last of which says what the agent "
        "had converged to.",
        "",
        "| task | arm | seed | first iteration (step) | greedy evaluations before it |",
        "|---|---|---|---|---|",
    ]
    for (task, arm), by_seed in sorted(groups.items()):
        if ARMS.get(arm, {}).get("coin") is None or arm.startswith("no-iterations"):
            continue
        for seed in sorted(by_seed):
            r = by_seed[seed]
            its = r["coin_iterations"]
            first = its[0][0] if its else None
            before = [e[1] for e in r["evals"] if first is not None and e[0] <= first]
            lines.append(
                f"| {task} | {arm} | {seed} | {first if first is not None else '-'} | "
                + (" ".join(f"{v:g}" for v in before) or "-")
                + " |"
            )
    return "\n".join(lines) + "\n"


def cmd_summary(args: argparse.Namespace) -> None:
    out = Path(args.dir)
    runs = load_runs(out)
    if not runs:
        raise SystemExit(f"continual summary: no runs in {out / 'runs'}")
    text = summarize(runs)
    (out / "summary.md").write_text(text)
    print(text)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "summary":
        p = argparse.ArgumentParser(prog="continual.py summary")
        p.add_argument("dir")
        cmd_summary(p.parse_args(argv[1:]))
        return
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", choices=sorted(TASKS), required=True)
    p.add_argument("--arm", nargs="+", required=True, help=f"one or more of {sorted(ARMS)}")
    p.add_argument("--seed", nargs="+", type=int, required=True)
    p.add_argument("--out", required=True, help="results folder (runs/ inside)")
    p.add_argument("--total-steps", type=int, default=None, help="override the budget (tests)")
    cmd_run(p.parse_args(argv))


if __name__ == "__main__":
    main()
