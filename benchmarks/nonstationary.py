"""Continual optimism where it matters: DQN on the bridge whose goal changes half-way.

The task: ``StepSwitchBridgeEnv`` (H=7, deterministic, step reward 0, a time limit of
``max_steps``), one-hot observations. For the first half of the budget the best
return is +30 (the right end of the bridge, 4 steps); from the switch on a path
leads from the bridge (column 4) down to a new goal worth +40 (6 steps). An agent
that stopped exploring keeps collecting +30; re-exploring after the change is what
*continual* COIN is for.

Every strategy trains the same DQN (TorchRL ``QValueActor`` MLP, ``DQNLoss`` on the
taken action, ``SoftUpdate``, Adam, ``ReplayBuffer(LazyTensorStorage)`` with the
strategy's ``RewardOffset`` as its sample-time transform), with the settings of
``SETTINGS``. Strategies are entries of ``STRATEGIES``; add one there, or on the
command line with ``--define NAME='{"kind": "coin", "coin": {...DualCOIN kwargs}}'``.

    python benchmarks/nonstationary.py run [--strategies ...] [--seeds 0 1 2 3 4] [--out DIR]
    python benchmarks/nonstationary.py summary DIR

``run`` writes one JSON per (strategy, seed) into ``DIR/runs/`` when the run ends; a
run whose JSON exists is skipped (resumable). Each JSON holds the strategy's full
spec, the settings, the code commit, the training episode returns with their env
step, the greedy evaluations (every ``budget / 20`` steps, in a separate env copy in
the layout in force at that step) and the COIN iterations (env step, bonus, offset).
``summary`` writes ``summary.md``, ``summary.csv`` and ``eval_returns.png`` into DIR.
"""

from __future__ import annotations

import argparse
import csv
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

# ---------------------------------------------------------------- settings
# The same for every strategy (only the exploration and the offset differ).
SETTINGS: dict[str, Any] = dict(
    H=7,  # the paper's non-stationary bridge (Figure 1b)
    slip_prob=0.0,
    step_reward=0.0,
    max_steps=25,  # time limit per episode (truncation, bootstrapped)
    total_steps=30_000,  # env steps per run (one run: about 1.5-3 min on one core)
    switch_fraction=0.5,  # the layout changes after this fraction of total_steps
    gamma=0.99,
    hidden=(64, 64),
    lr=1e-3,
    batch_size=64,
    # FIFO replay of the last 10,000 transitions: a buffer that held the whole run would
    # keep teaching the old layout (down from column 4 is a fall) to the end of the run
    buffer_size=10_000,
    learning_starts=1_000,
    updates_per_step=1,
    tau=0.005,  # SoftUpdate
    eps_init=1.0,  # epsilon-greedy strategies: annealed linearly ...
    eps_end=0.05,
    eps_fraction=0.1,  # ... over this fraction of total_steps, then constant
    eval_points=20,  # greedy evaluations per run, every total_steps / eval_points steps
    num_threads=1,
)
NEW_OPTIMUM = 40.0  # undiscounted return of the new goal's path (step reward 0)
OLD_OPTIMUM = 30.0
# criterion (README): mean of the last 2 evaluations >= 39
SOLVED_AT_END = 39.0

# ---------------------------------------------------------------- strategies
# kind: "coin" (DualCOIN raising a RewardOffset; greedy acting, or annealed
# epsilon-greedy with acting="egreedy"), "egreedy" (annealed epsilon-greedy), "greedy"
# (neither). "shift" is a constant offset for the
# "egreedy"/"greedy" kinds. "offset" holds RewardOffset keyword arguments, "coin" the
# DualCOIN keyword arguments (gamma and horizon come from SETTINGS). A trigger given
# as {"class": "TDErrorTrigger", "args": {...}} is built from torchrl_coin.coin.
# Every entry spells out what it uses, so that its committed runs keep their meaning
# when the package's defaults move.
#: DualCOIN of the tenth and eleventh screens' candidates: the converged trigger, the start
#: on the median per-step reward (eps_b where it is 0 or less), bonuses of half the start
_MEDIAN_START: dict[str, Any] = dict(
    trigger="converged",
    bonus_rule="start",
    bonus_fraction=0.5,
    initial_fraction=1.0,
    start_basis="median",
    start_floor=0.1,
    scale_basis="return",
)
STRATEGIES: dict[str, dict[str, Any]] = {
    "continual-coin": dict(
        kind="coin",
        offset=dict(terminal_correction=True),
        coin=dict(
            trigger="dispersion",
            bonus_rule="reference",
            max_offset_ratio=1.0,
            initial_fraction=None,
        ),
    ),
    "one-shot-coin": dict(
        kind="coin",
        offset=dict(terminal_correction=True),
        coin=dict(trigger="one-shot", bonus_rule="reference", initial_fraction=None),
    ),
    "egreedy": dict(kind="egreedy"),
    "reward-shift": dict(kind="egreedy", shift=0.5),
    "greedy": dict(kind="greedy"),
    # a diagnostic, not one of the compared strategies: continual iterations on a fixed
    # schedule (as in Figure 2), so that iterations surely happen after the switch
    # added 2026-12-15 (22:20 UTC), before any of their runs: the package's new parts,
    # the same settings as the coin_screen candidate "coin-absorbing" (a converged
    # trigger, optimism on the reward's scale, a learned absorbing terminal value),
    # continual and at most once
    "converged-coin": dict(
        kind="coin",
        offset=dict(terminal="absorbing"),
        coin=dict(
            trigger="converged",
            bonus_rule="scaled",
            bonus_fraction=0.5,
            initial_fraction=1.0,
            scale_basis="reward",
            start_basis=None,
            start_floor=None,
        ),
    ),
    "converged-once-coin": dict(
        kind="coin",
        offset=dict(terminal="absorbing"),
        coin=dict(
            trigger="converged-once",
            bonus_rule="scaled",
            bonus_fraction=0.5,
            initial_fraction=1.0,
            scale_basis="reward",
            start_basis=None,
            start_floor=None,
        ),
    ),
    # added 2026-12-17 (14:20 UTC), before any of its runs: coin_screen's ninth-screen
    # candidate "coin-capped-nt" (the capped terminal value, the start at the largest
    # per-step reward, eps_b where none, the bonus on the return basis)
    "capped-nt-coin": dict(
        kind="coin",
        offset=dict(terminal="capped"),
        coin=dict(
            trigger="converged",
            bonus_rule="scaled",
            bonus_fraction=0.5,
            initial_fraction=1.0,
            start_basis="nonterminal",
            scale_basis="return",
            start_floor=None,
        ),
    ),
    # the tenth screen's candidate (benchmarks/results/coin_screen/, coin-capped-median)
    "capped-median-coin": dict(kind="coin", offset=dict(terminal="capped"), coin=_MEDIAN_START),
    # the eleventh screen's candidate (coin-median): the median cap too; on this task every
    # step pays 0, so its runs are capped-median-coin's (seed 0 run to check)
    "median-coin": dict(
        kind="coin", offset=dict(terminal="capped", cap="median"), coin=_MEDIAN_START
    ),
    # the twelfth screen's candidate (coin-median-floor): the start floored at 0.5
    "median-floor-coin": dict(
        kind="coin",
        offset=dict(terminal="capped", cap="median"),
        coin={**_MEDIAN_START, "start_floor": 0.5},
    ),
    # the thirteenth screen's candidate (coin-ending): median-floor-coin with the capped
    # value's charge at least the largest terminal reward seen
    "ending-floor-coin": dict(
        kind="coin",
        offset=dict(terminal="capped", cap="median", ending_floor=True),
        coin={**_MEDIAN_START, "start_floor": 0.5},
    ),
    # registered 2026-12-17 (22:08 UTC), before any of its runs: ending-floor-coin with the
    # converged trigger fitted to terminal values that do not follow B: learning also read
    # from the recent TD errors' fall, the absorption test asking for the drop the terminal
    # value implies over the mean episode length (ConvergedTrigger's accept_fitted and
    # value_drop="horizon")
    "ending-floor-horizon-coin": dict(
        kind="coin",
        offset=dict(terminal="capped", cap="median", ending_floor=True),
        coin={
            **_MEDIAN_START,
            "start_floor": 0.5,
            "trigger_options": {"accept_fitted": True, "value_drop": "horizon"},
        },
    ),
    # registered 2026-12-17 (22:18 UTC), before any of its runs: ending-floor-horizon-coin with
    # every raise of the offset past its start charged to the absorbing state as the closed
    # form charges it (RewardOffset's iteration_charge): the start keeps the capped value's
    # charge, each COIN iteration lowers every value by b / (1 - gamma)
    "ending-iteration-coin": dict(
        kind="coin",
        offset=dict(terminal="capped", cap="median", ending_floor=True, iteration_charge=True),
        coin={
            **_MEDIAN_START,
            "start_floor": 0.5,
            "trigger_options": {"accept_fitted": True, "value_drop": "horizon"},
        },
    ),
    # registered 2026-12-18, before any of its runs: the fourteenth screen's candidate
    # (coin-ending-egreedy): ending-floor-coin with annealed epsilon-greedy acting
    "ending-floor-egreedy-coin": dict(
        kind="coin",
        acting="egreedy",
        offset=dict(terminal="capped", cap="median", ending_floor=True),
        coin={**_MEDIAN_START, "start_floor": 0.5},
    ),
    # ablations of ending-floor-egreedy-coin (registered 2026-12-18, 08:50 UTC, before their
    # runs): without the ending floor, and without COIN iterations (the converged trigger
    # at threshold 0: it measures as the default's does and never fires)
    "median-floor-egreedy-coin": dict(
        kind="coin",
        acting="egreedy",
        offset=dict(terminal="capped", cap="median"),
        coin={**_MEDIAN_START, "start_floor": 0.5},
    ),
    "ending-floor-egreedy-fixed-coin": dict(
        kind="coin",
        acting="egreedy",
        offset=dict(terminal="capped", cap="median", ending_floor=True),
        coin={**_MEDIAN_START, "start_floor": 0.5, "trigger_options": {"threshold": 0.0}},
    ),
    "schedule-coin": dict(
        kind="coin",
        offset=dict(terminal_correction=True),
        coin=dict(
            trigger={"class": "ScheduleTrigger", "args": {"every": 3000, "unit": "steps"}},
            bonus_rule="reference",
            max_offset_ratio=1.0,
            initial_fraction=None,
        ),
    ),
}
DEFAULT_STRATEGIES = ["continual-coin", "one-shot-coin", "egreedy", "reward-shift", "greedy"]


def git_commit() -> dict[str, Any]:
    return code_commit("torchrl_coin", "benchmarks/nonstationary.py")


def _build_trigger(spec: Any) -> Any:
    if isinstance(spec, dict):
        import torchrl_coin.coin as coin_mod

        cls = getattr(coin_mod, spec["class"], None)
        if cls is None:
            raise KeyError(
                f"nonstationary: trigger class {spec['class']!r} not found in torchrl_coin.coin"
            )
        args = dict(spec.get("args", {}))
        children = [_build_trigger(c) for c in spec.get("children", [])]
        return cls(*children, **args)
    return spec


# ---------------------------------------------------------------- one run
def run_one(
    name: str, spec: dict[str, Any], seed: int, settings: dict[str, Any], code: dict | None = None
) -> dict:
    """One training run; ``code`` is the commit record (taken once per sweep, at its start)."""
    import torch
    from tensordict.nn import TensorDictSequential
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
    from torchrl.modules import MLP, EGreedyModule, QValueActor
    from torchrl.objectives import DQNLoss, SoftUpdate

    from torchrl_coin import DualCOIN, RewardOffset
    from torchrl_coin.coin import OffsetGuard
    from torchrl_coin.envs import BridgeEnv, StepSwitchBridgeEnv
    from torchrl_coin.experimental import AbsorbingRewardOffset

    s = settings
    torch.set_num_threads(s["num_threads"])
    torch.manual_seed(seed)
    total = s["total_steps"]
    switch_at = round(s["switch_fraction"] * total)
    eval_every = total // s["eval_points"]
    env_kw = dict(slip_prob=s["slip_prob"], step_reward=s["step_reward"])
    base = StepSwitchBridgeEnv(s["H"], switch_at_step=switch_at, seed=seed, **env_kw)
    env = TransformedEnv(base, Compose(StepCounter(s["max_steps"]), RewardSum()))
    n_obs = base.num_cells
    qnet = QValueActor(
        MLP(in_features=n_obs, out_features=base.num_actions, num_cells=list(s["hidden"])),
        in_keys=["observation"],
        spec=env.action_spec,
    )
    kind = spec["kind"]
    explore = None
    if kind == "egreedy" or (kind == "coin" and spec.get("acting") == "egreedy"):
        explore = EGreedyModule(
            env.action_spec,
            eps_init=s["eps_init"],
            eps_end=s["eps_end"],
            annealing_num_steps=max(1, int(s["eps_fraction"] * total)),
        )
        policy = TensorDictSequential(qnet, explore)
    elif kind in ("greedy", "coin"):
        policy = qnet
    else:
        raise KeyError(f"nonstationary: strategy {name!r} has unknown kind {kind!r}")

    offset = None
    if kind == "coin":
        okw = dict(spec.get("offset", {}))
        # a strategy's offset as it is written: plain unless it names a terminal mode, the
        # capped value with the largest per-step reward and no floor unless it names them
        if okw.pop("terminal_correction", False):
            okw["terminal"] = "closed-form"
        okw.setdefault("terminal", "plain")
        if okw["terminal"] == "capped":
            okw.setdefault("cap", "largest")
            okw.setdefault("ending_floor", False)
        if okw["terminal"] != "plain":
            okw.setdefault("gamma", s["gamma"])
        experimental = okw["terminal"] == "absorbing" or okw.get("iteration_charge", False)
        if okw["terminal"] == "absorbing":
            okw.setdefault("absorbing_tau", s["tau"])  # the target network's lag
        offset = (AbsorbingRewardOffset if experimental else RewardOffset)(0.0, **okw)
    elif spec.get("shift"):
        offset = RewardOffset(float(spec["shift"]), terminal="plain")
    rb = ReplayBuffer(
        storage=LazyTensorStorage(s["buffer_size"]),
        batch_size=s["batch_size"],
        transform=offset,
    )
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=s["gamma"])
    updater = SoftUpdate(loss, tau=s["tau"])
    optim = torch.optim.Adam(loss.parameters(), lr=s["lr"])
    coin = None
    if kind == "coin":
        ckw = dict(spec.get("coin", {}))
        if "trigger" in ckw:
            ckw["trigger"] = _build_trigger(ckw["trigger"])
        guard = {k: ckw.pop(k) for k in ("max_offset", "max_offset_ratio") if k in ckw}
        if guard:
            ckw["guard"] = OffsetGuard(**guard)
        ckw = dual_coin_kwargs(
            ckw, gamma=s["gamma"], horizon=s["max_steps"], offset=float(offset.offset)
        )
        coin = DualCOIN(offset, qnet, rb, gamma=s["gamma"], loss_module=loss, **ckw)

    eval_env = TransformedEnv(
        BridgeEnv(s["H"], seed=seed + 10_000, **env_kw), StepCounter(s["max_steps"])
    )

    def evaluate() -> float:
        if base.switched and not bool(eval_env.base_env.layout_changed):
            eval_env.base_env.switch_layout()  # the layout in force in training
        with torch.no_grad():
            ro = eval_env.rollout(s["max_steps"], qnet, break_when_any_done=True)
        return float(ro["next", "reward"].sum())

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
    losses: list[list[float]] = []
    offsets_log: list[list[float]] = []
    coin_log: list[list[Any]] = []  # the controller's and trigger's metrics per evaluation
    t0 = time.time()
    td = env.reset()
    loss_sum, loss_n = 0.0, 0
    for step in range(total):
        with torch.no_grad():
            td = policy(td)
        td, td_next = env.step_and_maybe_reset(td)
        tr = td.select(*keep, strict=False).unsqueeze(0)
        rb.extend(tr)
        if coin is not None:
            coin.observe(tr)
        if bool(td["next", "done"]):
            episodes.append([step + 1, float(td["next", "episode_reward"])])
        if step + 1 >= s["learning_starts"]:
            for _ in range(s["updates_per_step"]):
                sample = rb.sample()
                out = loss(sample)
                optim.zero_grad()
                out["loss"].backward()
                optim.step()
                updater.step()
                if coin is not None:
                    coin.observe_loss(sample)
                loss_sum += float(out["loss"].detach())
                loss_n += 1
        if coin is not None:
            coin.step()
        if explore is not None:
            explore.step(1)
        td = td_next
        if (step + 1) % eval_every == 0:
            layout = "changed" if base.switched else "stationary"
            evals.append([step + 1, evaluate(), layout])
            losses.append([step + 1, loss_sum / max(1, loss_n)])
            loss_sum, loss_n = 0.0, 0
            if offset is not None:
                offsets_log.append([step + 1, float(offset.offset)])
            if coin is not None:
                coin_log.append([step + 1, coin.metrics()])
    wall = time.time() - t0
    return dict(
        strategy=name,
        spec=spec,
        seed=seed,
        settings=settings,
        switch_at_step=switch_at,
        episodes=episodes,
        evals=evals,
        mean_loss=losses,
        offset=offsets_log,
        coin_iterations=[list(h) for h in coin.history] if coin is not None else [],
        coin_metrics=coin_log,
        final_offset=float(offset.offset) if offset is not None else 0.0,
        wall_s=wall,
        **(code if code is not None else git_commit()),
        torch=torch.__version__,
        torchrl=__import__("torchrl").__version__,
        python=platform.python_version(),
        host=platform.node(),
    )


# ---------------------------------------------------------------- sweep
def run_path(out: Path, name: str, seed: int) -> Path:
    return out / "runs" / f"{name.replace('/', '_')}__seed{seed}.json"


def cmd_run(args: argparse.Namespace, strategies: dict[str, dict[str, Any]]) -> None:
    out = (
        Path(args.out) if args.out else Path("runs") / time.strftime("nonstationary-%Y%m%d-%H%M%S")
    )
    (out / "runs").mkdir(parents=True, exist_ok=True)
    settings = dict(SETTINGS)
    if args.total_steps:
        settings["total_steps"] = args.total_steps
        settings["buffer_size"] = max(settings["buffer_size"], args.total_steps)
    names = args.strategies or DEFAULT_STRATEGIES
    for n in names:
        if n not in strategies:
            raise KeyError(
                f"nonstationary: unknown strategy {n!r}; known: {sorted(strategies)} "
                "(add one with --define NAME=JSON)"
            )
    # the code is imported once per process: the commit at the start is the one that runs
    code = git_commit()
    print(f"results in {out}; code {code}", flush=True)
    for seed in args.seeds:  # seed-major: a partial sweep still compares strategies
        for n in names:
            path = run_path(out, n, seed)
            if path.exists():
                print(f"skip {path.name} (exists)", flush=True)
                continue
            t = time.time()
            res = run_one(n, strategies[n], seed, settings, code)
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(res))
            os.replace(tmp, path)
            last = [e[1] for e in res["evals"][-2:]]
            print(
                f"{n} seed {seed}: last evals {last}, iterations {len(res['coin_iterations'])}, "
                f"offset {res['final_offset']:.3f}, {time.time() - t:.0f}s",
                flush=True,
            )


# ---------------------------------------------------------------- summary
def load_runs(out: Path) -> dict[str, list[dict]]:
    runs: dict[str, list[dict]] = {}
    for p in sorted((out / "runs").glob("*.json")):
        r = json.loads(p.read_text())
        runs.setdefault(r["strategy"], []).append(r)
    for v in runs.values():
        v.sort(key=lambda r: r["seed"])
    return runs


def run_metrics(r: dict) -> dict[str, Any]:
    sw = r["switch_at_step"]
    pre = [e[1] for e in r["evals"] if e[2] == "stationary"]
    post = [e[1] for e in r["evals"] if e[2] == "changed"]
    end = sum(e[1] for e in r["evals"][-2:]) / 2
    iters = r["coin_iterations"]
    found = [e[0] for e in r["episodes"] if e[0] > sw and e[1] >= NEW_OPTIMUM - 1]
    return dict(
        seed=r["seed"],
        pre_last=pre[-1] if pre else math.nan,
        reached_30_pre=bool(pre) and pre[-1] >= OLD_OPTIMUM - 1,
        ever_40_post=any(v >= NEW_OPTIMUM - 1 for v in post),
        end=end,
        solved_end=end >= SOLVED_AT_END,
        auc=sum(e[1] for e in r["evals"]) / len(r["evals"]),
        auc_pre=sum(pre) / len(pre) if pre else math.nan,
        auc_post=sum(post) / len(post) if post else math.nan,
        iterations=len(iters),
        iterations_post=sum(1 for it in iters if it[0] > sw),
        last_iteration=iters[-1][0] if iters else None,
        train_40=len(found),  # training episodes that reached the new goal
        first_40=found[0] if found else None,
        final_offset=r["final_offset"],
        commit=(r.get("commit") or "")[:10] + ("+dirty" if r.get("dirty") else ""),
    )


def cmd_summary(args: argparse.Namespace) -> None:
    out = Path(args.dir)
    runs = load_runs(out)
    if not runs:
        raise SystemExit(f"nonstationary summary: no runs in {out / 'runs'}")
    rows = []
    lines = [
        "| strategy | seeds | reached 30 before switch | reached 40 after (ever) | "
        "new optimum at end (last 2 evals >= 39) | AUC all | AUC pre | AUC post | "
        "COIN iterations (post-switch) | step of the last iteration | final offset | "
        "training episodes at +40 (first at step) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = [n for n in STRATEGIES if n in runs] + sorted(n for n in runs if n not in STRATEGIES)
    for name in order:
        ms = [run_metrics(r) for r in runs[name]]
        n = len(ms)

        def mean(key: str, ms: list = ms) -> float:
            return sum(m[key] for m in ms) / len(ms)

        row = dict(
            strategy=name,
            seeds=" ".join(str(m["seed"]) for m in ms),
            n=n,
            reached_30_pre=sum(m["reached_30_pre"] for m in ms),
            ever_40_post=sum(m["ever_40_post"] for m in ms),
            solved_end=sum(m["solved_end"] for m in ms),
            end_returns=" ".join(f"{m['end']:g}" for m in ms),
            auc=mean("auc"),
            auc_pre=mean("auc_pre"),
            auc_post=mean("auc_post"),
            iterations=" ".join(str(m["iterations"]) for m in ms),
            iterations_post=" ".join(str(m["iterations_post"]) for m in ms),
            final_offset=" ".join(f"{m['final_offset']:.2f}" for m in ms),
            last_iteration=" ".join(str(m["last_iteration"] or "-") for m in ms),
            train_40=" ".join(str(m["train_40"]) for m in ms),
            first_40=" ".join(str(m["first_40"] or "-") for m in ms),
            commits=" ".join(sorted({m["commit"] for m in ms})),
        )
        rows.append(row)
        lines.append(
            f"| {name} | {n} | {row['reached_30_pre']}/{n} | {row['ever_40_post']}/{n} | "
            f"{row['solved_end']}/{n} (end: {row['end_returns']}) | {row['auc']:.1f} | "
            f"{row['auc_pre']:.1f} | {row['auc_post']:.1f} | {row['iterations']} "
            f"({row['iterations_post']}) | {row['last_iteration']} | {row['final_offset']} | "
            f"{row['train_40']} ({row['first_40']}) |"
        )
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    any_run = next(iter(runs.values()))[0]
    head = [
        "# Non-stationary bridge (DQN): summary",
        "",
        f"Switch at env step {any_run['switch_at_step']} of {any_run['settings']['total_steps']}; "
        f"greedy evaluation every {any_run['settings']['total_steps'] // any_run['settings']['eval_points']} "
        "steps in the layout in force. Per strategy: seeds with the last pre-switch "
        "evaluation at 30, with any post-switch evaluation at 40, with the mean of the last "
        "2 evaluations >= 39 (the criterion); AUC = mean evaluation return over all / "
        "pre-switch / post-switch evaluations (mean over seeds); COIN iterations per seed "
        "(of which after the switch), the env step of the last one, the final offset, and "
        "the training episodes that reached the +40 goal (and the step of the first), per seed.",
        "",
    ]
    (out / "summary.md").write_text("\n".join(head + lines) + "\n")
    print("\n".join(lines))
    plot(runs, order, out / "eval_returns.png")


def plot(runs: dict[str, list[dict]], order: list[str], path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np
    except ImportError:
        print("matplotlib not installed: no plot", file=sys.stderr)
        return
    fig, ax = plt.subplots(figsize=(11, 5))
    for name in order:
        rs = runs[name]
        steps = np.array([e[0] for e in rs[0]["evals"]])
        vals = np.array([[e[1] for e in r["evals"]] for r in rs if len(r["evals"]) == len(steps)])
        m, sd = vals.mean(0), vals.std(0)
        (line,) = ax.plot(steps, m, label=f"{name} (n={len(vals)})")
        ax.fill_between(steps, m - sd, m + sd, color=line.get_color(), alpha=0.15)
        its = [it[0] for r in rs for it in r["coin_iterations"]]
        if its:
            ax.plot(
                its,
                np.full(len(its), -12.0 - 0.8 * order.index(name)),
                "|",
                color=line.get_color(),
                ms=6,
                alpha=0.5,
            )
    sw = next(iter(runs.values()))[0]["switch_at_step"]
    ax.axvline(sw, color="k", ls="--", lw=1, label="layout switch")
    ax.axhline(NEW_OPTIMUM, color="grey", ls=":", lw=1)
    ax.axhline(OLD_OPTIMUM, color="grey", ls=":", lw=1)
    ax.set_xlabel("env steps")
    ax.set_ylabel("greedy evaluation return (mean +- std over seeds)")
    ax.set_title("Non-stationary bridge H=7 (DQN); ticks below 0: COIN iterations")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train the strategies (resumable)")
    r.add_argument("--strategies", nargs="+", default=None, help=f"default: {DEFAULT_STRATEGIES}")
    r.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    r.add_argument("--out", default=None, help="results folder (default: a new one under runs/)")
    r.add_argument("--total-steps", type=int, default=None, help="override the budget (tests)")
    r.add_argument(
        "--define",
        action="append",
        default=[],
        metavar="NAME=JSON",
        help='add or replace a strategy, e.g. my-coin=\'{"kind": "coin", "offset": '
        '{"terminal_correction": true}, "coin": {"trigger": "dispersion"}}\'',
    )
    s = sub.add_parser("summary", help="tables and plot of a results folder")
    s.add_argument("dir")
    args = p.parse_args(argv)
    if args.cmd == "run":
        strategies = dict(STRATEGIES)
        for d in args.define:
            name, _, js = d.partition("=")
            if not name or not js:
                raise ValueError(f"nonstationary: --define expects NAME=JSON, got {d!r}")
            strategies[name] = json.loads(js)
            if args.strategies is None:
                args.strategies = [*DEFAULT_STRATEGIES, name]
        cmd_run(args, strategies)
    else:
        cmd_summary(args)


if __name__ == "__main__":
    main()
