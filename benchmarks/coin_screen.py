"""Screening of dual-COIN default candidates under the six-domain suite's protocol.

Each candidate is a set of ``DQNConfig`` fields registered as a strategy of the suite
(``benchmarks/dqn_suite.py``: same ``COMMON`` settings, budgets, evaluation schedule,
statistics and run files) and run with each loss form of the suite's loss axis
(``all-action``: ``AllActionDQNLoss`` at weight 0.3; ``dqn``: TorchRL's ``DQNLoss``), so
that a candidate is compared with ``greedy`` and ``egreedy`` *with the same loss*. The candidates, the
queue order and the selection rule are fixed in ``benchmarks/results/coin_screen/README.md``
before the runs.

Usage (from the repository root, resumable: a finished run is never redone)::

    python benchmarks/coin_screen.py run --workers 2 --out benchmarks/results/coin_screen
    python benchmarks/coin_screen.py select --out benchmarks/results/coin_screen

``run`` without ``--strategies`` runs :data:`QUEUE` in order (strategy by strategy), or
with ``--third`` ... ``--fourteenth`` that screen's queue; with ``--strategies`` it is the
suite's ``run`` with the candidates registered.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: the converged trigger and the task-scaled optimism shared by every COIN candidate
_COIN: dict[str, Any] = {
    "strategy": "dual-coin",
    "trigger": "converged",
    "bonus_rule": "scaled",
    "bonus_fraction": 0.5,
    "initial_fraction": 1.0,
    # the package defaults when the screens ran (they moved since): each candidate says
    # what it changes
    "scale_basis": "reward",
    "start_basis": None,
    "start_floor": None,
    "terminal_cap": "largest",
    "terminal_ending_floor": False,
}

#: candidate name -> DQNConfig fields (the loss comes from the suite's loss axis)
CANDIDATES: dict[str, dict[str, Any]] = {
    "coin-absorbing": {**_COIN, "terminal": "absorbing"},
    "coin-plain": {**_COIN, "terminal": "plain"},
    "coin-closed": {**_COIN, "terminal": "closed-form"},
    "coin-absorbing-once": {**_COIN, "trigger": "converged-once", "terminal": "absorbing"},
    "coin-absorbing-return": {**_COIN, "terminal": "absorbing", "scale_basis": "return"},
    # the third screen (registered 2026-12-15, 22:50 UTC, before its runs): the start sized
    # by the largest non-terminal reward, the bonus on the return basis
    "coin-nt": {
        **_COIN,
        "terminal": "absorbing",
        "start_basis": "nonterminal",
        "scale_basis": "return",
    },
    "coin-nt-once": {
        **_COIN,
        "trigger": "converged-once",
        "terminal": "absorbing",
        "start_basis": "nonterminal",
        "scale_basis": "return",
    },
    # the fourth screen (registered 2026-12-17, before its runs): the start sized by the
    # return bound that tells per-step rewards from terminal ones (``start_basis="bound"``),
    # the bonus on the return basis
    "coin-bound": {
        **_COIN,
        "terminal": "closed-form",
        "start_basis": "bound",
        "scale_basis": "return",
    },
    "coin-bound-absorbing": {
        **_COIN,
        "terminal": "absorbing",
        "start_basis": "bound",
        "scale_basis": "return",
    },
    # the fifth screen (registered 2026-12-17, before its runs): coin-absorbing with the
    # absorbing value advanced once per sampled terminal transition
    "coin-absorbing-visits": {**_COIN, "terminal": "absorbing", "absorbing_clock": "terminals"},
    # the sixth screen (registered 2026-12-17, 11:10 UTC, before its runs): the terminal
    # clock with the bound start floored at eps_b, and the batch clock
    "coin-visits-floor": {
        **_COIN,
        "terminal": "absorbing",
        "absorbing_clock": "terminals",
        "start_basis": "bound",
        "start_floor": 0.1,
    },
    "coin-absorbing-batches": {**_COIN, "terminal": "absorbing", "absorbing_clock": "batches"},
    # the seventh screen (registered 2026-12-17, 12:59 UTC, before its runs): with
    # DQNLoss, the bound start floored at eps_b, the closed form and the terminal clock,
    # the bonus on the return basis
    "coin-bound-floor": {
        **_COIN,
        "terminal": "closed-form",
        "start_basis": "bound",
        "start_floor": 0.1,
        "scale_basis": "return",
    },
    "coin-visits-floor-return": {
        **_COIN,
        "terminal": "absorbing",
        "absorbing_clock": "terminals",
        "start_basis": "bound",
        "start_floor": 0.1,
        "scale_basis": "return",
    },
    # the eighth screen (registered 2026-12-17, 13:18 UTC, before its runs): the second
    # screen's candidates with the terminal value capped at the per-step reward
    "coin-capped": {**_COIN, "terminal": "capped"},
    # the ninth screen (registered 2026-12-17, 14:15 UTC, before its runs): the capped
    # terminal value with the third screen's start (the largest per-step reward, eps_b
    # where none) and return-basis bonus, so that B stays within c where a step pays
    "coin-capped-nt": {
        **_COIN,
        "terminal": "capped",
        "start_basis": "nonterminal",
        "scale_basis": "return",
    },
    # the tenth screen (registered 2026-12-17, 15:56 UTC, before its runs): the capped
    # terminal value with a start sized by the median (typical) per-step reward, floored at
    # eps_b, and a bonus of half that start per iteration
    "coin-capped-median": {
        **_COIN,
        "terminal": "capped",
        "start_basis": "median",
        "start_floor": 0.1,
        "bonus_rule": "start",
        "scale_basis": "return",
    },
    # the eleventh screen (registered 2026-12-17, 16:10 UTC, before its runs): the tenth
    # screen's candidate with the capped value's c read from the median per-step reward too
    "coin-median": {
        **_COIN,
        "terminal": "capped",
        "terminal_cap": "median",
        "start_basis": "median",
        "start_floor": 0.1,
        "bonus_rule": "start",
        "scale_basis": "return",
    },
    # the twelfth screen (registered 2026-12-17, 16:25 UTC, before its runs): coin-median
    # with the start floored at reward shift's constant (0.5) instead of eps_b
    "coin-median-floor": {
        **_COIN,
        "terminal": "capped",
        "terminal_cap": "median",
        "start_basis": "median",
        "start_floor": 0.5,
        "bonus_rule": "start",
        "scale_basis": "return",
    },
    # the thirteenth screen (registered 2026-12-17, 18:44 UTC, before its runs):
    # coin-median-floor with the capped value's charge raised to the largest ending found
    "coin-ending": {
        **_COIN,
        "terminal": "capped",
        "terminal_cap": "median",
        "terminal_ending_floor": True,
        "start_basis": "median",
        "start_floor": 0.5,
        "bonus_rule": "start",
        "scale_basis": "return",
    },
    # the fourteenth screen (registered 2026-12-18, before its runs): coin-ending's offset
    # and controller with annealed epsilon-greedy acting
    "coin-ending-egreedy": {
        **_COIN,
        "strategy": "dual-coin-egreedy",
        "terminal": "capped",
        "terminal_cap": "median",
        "terminal_ending_floor": True,
        "start_basis": "median",
        "start_floor": 0.5,
        "bonus_rule": "start",
        "scale_basis": "return",
    },
}

# ablations of the defaults (registered 2026-12-18, 08:50 UTC, before their runs;
# benchmarks/results/coin_confirm/README.md): coin-ending-egreedy without the ending
# floor, and without COIN iterations (the converged trigger kept, at threshold 0, so
# that it measures as the default does and never fires)
CANDIDATES["coin-median-floor-egreedy"] = {
    **CANDIDATES["coin-ending-egreedy"],
    "terminal_ending_floor": False,
}
CANDIDATES["coin-ending-egreedy-fixed"] = {
    **CANDIDATES["coin-ending-egreedy"],
    "trigger_options": {"threshold": 0.0},
}

# the six-domain confirmation of the continual study's configuration (registered before
# its runs: benchmarks/results/continual_confirm/README.md): greedy acting, Definition 5
# on the latest collected transitions (GreedyTDTrigger's defaults), the paper's dual
# bonus, the offset starting at eps_b, the learned absorbing terminal value; its twin
# whose trigger measures and never fires (threshold 0); the package's defaults as they
# are at the commit that runs them
CANDIDATES["coin-greedy-td-absorbing"] = {
    "strategy": "dual-coin",
    "terminal": "absorbing",
    "trigger": "greedy-td",
    "bonus_rule": "paper",
    "initial_fraction": None,
    "start_basis": None,
    "start_floor": None,
    "scale_basis": "reward",
}
CANDIDATES["coin-greedy-td-absorbing-never"] = {
    **CANDIDATES["coin-greedy-td-absorbing"],
    "trigger_options": {"threshold": 0.0},
}
CANDIDATES["package-defaults"] = {"strategy": "dual-coin-egreedy"}
# the paper's greedy dual-COIN with the package's parts, one argument away from the
# defaults (DQNConfig(strategy="dual-coin")): measured beside the confirmation's arms on
# the same seeds (benchmarks/results/continual_confirm/README.md), no rule judges it
CANDIDATES["package-greedy"] = {"strategy": "dual-coin"}

#: (strategy, loss form) in the queue's order
QUEUE: tuple[tuple[str, str], ...] = (
    ("greedy", "all-action"),
    ("egreedy", "all-action"),
    ("coin-absorbing", "all-action"),
    ("coin-plain", "all-action"),
    ("coin-closed", "all-action"),
    ("coin-absorbing", "dqn"),
    ("greedy", "dqn"),
    ("coin-absorbing-once", "all-action"),
    ("coin-absorbing-return", "all-action"),
)

#: the third screen's queue (its baselines are the second screen's)
QUEUE_THIRD: tuple[tuple[str, str], ...] = (
    ("coin-nt", "all-action"),
    ("coin-nt-once", "all-action"),
)

#: the fourth screen's queue (``greedy`` with ``DQNLoss`` is the baseline the second
#: screen did not reach; ``egreedy`` with ``DQNLoss`` is the suite's)
QUEUE_FOURTH: tuple[tuple[str, str], ...] = (
    ("coin-bound", "all-action"),
    ("coin-bound-absorbing", "all-action"),
    ("coin-bound", "dqn"),
    ("greedy", "dqn"),
)

#: the fifth screen's queue (the fourth screen's ``coin-bound`` with ``DQNLoss`` waits)
QUEUE_FIFTH: tuple[tuple[str, str], ...] = (
    ("coin-absorbing-visits", "all-action"),
    ("greedy", "dqn"),
    ("coin-absorbing-visits", "dqn"),
)

#: the sixth screen's queue
QUEUE_SIXTH: tuple[tuple[str, str], ...] = (
    ("coin-visits-floor", "all-action"),
    ("coin-absorbing-batches", "all-action"),
)

#: the seventh screen's queue (every candidate with ``DQNLoss``; its baselines are the
#: fifth screen's ``greedy`` and the suite's ``egreedy`` with that loss)
QUEUE_SEVENTH: tuple[tuple[str, str], ...] = (
    ("coin-bound-floor", "dqn"),
    ("coin-visits-floor-return", "dqn"),
    ("coin-visits-floor", "dqn"),
)

#: the eighth screen's queue (baselines: ``greedy`` and ``egreedy`` with each loss)
QUEUE_EIGHTH: tuple[tuple[str, str], ...] = (
    ("coin-capped", "dqn"),
    ("coin-capped", "all-action"),
)

#: the ninth screen's queue and envs (LunarLander-v3 added: the eighth screen's candidate
#: failed it in the six-domain confirmation)
QUEUE_NINTH: tuple[tuple[str, str], ...] = (
    ("coin-capped-nt", "dqn"),
    ("greedy", "dqn"),
)
ENVS_NINTH = ("CartPole-v1", "MiniGrid-Empty-Random-6x6-v0", "LunarLander-v3")

#: the tenth screen's queue (its baselines are the ninth screen's); its envs are the
#: ninth screen's, LunarLander-v3 first (the env that broke every earlier start)
QUEUE_TENTH: tuple[tuple[str, str], ...] = (("coin-capped-median", "dqn"),)
ENVS_TENTH = ("LunarLander-v3", "MiniGrid-Empty-Random-6x6-v0", "CartPole-v1")

#: the eleventh screen's queue (envs and baselines: the tenth screen's)
QUEUE_ELEVENTH: tuple[tuple[str, str], ...] = (("coin-median", "dqn"),)
#: the twelfth screen's queue (envs and baselines: the tenth screen's)
QUEUE_TWELFTH: tuple[tuple[str, str], ...] = (("coin-median-floor", "dqn"),)
#: the thirteenth screen's queue (envs and baselines: the tenth screen's)
QUEUE_THIRTEENTH: tuple[tuple[str, str], ...] = (("coin-ending", "dqn"),)
#: the fourteenth screen's queue (envs and baselines: the tenth screen's)
QUEUE_FOURTEENTH: tuple[tuple[str, str], ...] = (("coin-ending-egreedy", "dqn"),)

#: ``run``'s flag for each later screen's queue
SCREEN_FLAGS: dict[str, tuple[tuple[str, str], ...]] = {
    "--third": QUEUE_THIRD,
    "--fourth": QUEUE_FOURTH,
    "--fifth": QUEUE_FIFTH,
    "--sixth": QUEUE_SIXTH,
    "--seventh": QUEUE_SEVENTH,
    "--eighth": QUEUE_EIGHTH,
    "--ninth": QUEUE_NINTH,
    "--tenth": QUEUE_TENTH,
    "--eleventh": QUEUE_ELEVENTH,
    "--twelfth": QUEUE_TWELFTH,
    "--thirteenth": QUEUE_THIRTEENTH,
    "--fourteenth": QUEUE_FOURTEENTH,
}
#: the screens whose env set is not :data:`ENVS`: (envs, selection file)
SCREEN_ENVS: dict[str, tuple[tuple[str, ...], str]] = {
    "--ninth": (ENVS_NINTH, "selection_ninth.md"),
    "--tenth": (ENVS_TENTH, "selection_tenth.md"),
    "--eleventh": (ENVS_TENTH, "selection_eleventh.md"),
    "--twelfth": (ENVS_TENTH, "selection_twelfth.md"),
    "--thirteenth": (ENVS_TENTH, "selection_thirteenth.md"),
    "--fourteenth": (ENVS_TENTH, "selection_fourteenth.md"),
}

#: the screening envs and seeds (selection seeds only)
ENVS = ("CartPole-v1", "MiniGrid-Empty-Random-6x6-v0")
SEEDS = (0, 1)

#: how the first version of this script (commit e80aa90, before the suite had a loss
#: axis) named a loss form inside the strategy: ``coin-absorbing@aa``
_OLD_SUFFIX = {"aa": "all-action", "dqn": "dqn"}


def _register() -> Any:
    from coinbench import protocol

    protocol.STRATEGIES.update(CANDIDATES)
    protocol.ALL_STRATEGIES.update(CANDIDATES)
    return protocol


def import_runs(src: str | Path, out: str | Path) -> list[str]:
    """Copies finished runs of the first version (``<env>__<name>@<aa|dqn>__<seed>``) into
    ``out/runs`` under the suite's names (``<env>__<name>__<loss>__<seed>``), strategy
    renamed in the JSON; their settings are what :data:`CANDIDATES` with the suite's
    loss axis give. Returns the new names."""
    import json
    import shutil

    src, runs = Path(src), Path(out) / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    done = []
    for meta_path in sorted(src.glob("*.json")):
        meta = json.loads(meta_path.read_text())
        strategy, _, suffix = meta["strategy"].partition("@")
        if suffix not in _OLD_SUFFIX:
            continue
        name = f"{meta['env_id']}__{strategy}__{_OLD_SUFFIX[suffix]}__{meta['seed']}"
        stem = meta_path.with_suffix("")
        for ext in (".csv", "_eval.csv"):
            shutil.copyfile(f"{stem}{ext}", runs / f"{name}{ext}")
        meta.update(name=name, strategy=strategy, screen_name=meta_path.stem)
        (runs / f"{name}.json").write_text(json.dumps(meta, indent=1) + "\n")
        done.append(name)
    return done


#: the suite's per-env normalisation (``random``, ``threshold``), fixed before any result
NORMALISATION: dict[str, tuple[float, float]] = {
    "CartPole-v1": (25.0, 475.0),
    "MiniGrid-Empty-Random-6x6-v0": (0.22, 0.9),
    "LunarLander-v3": (-191.0, 200.0),
}
#: the par margin of the selection rule, in normalised units
MARGIN = 0.1
#: the baselines each candidate must not fall behind (with the candidate's loss form)
BASELINES: tuple[str, ...] = ("greedy", "egreedy")


def _auc(csv_path: Path, budget: int) -> float:
    """The suite's AUC: mean over env steps of the return of the episode each step is in."""
    import csv

    with open(csv_path) as f:
        rows = [(int(r["env_step"]), float(r["episode_return"])) for r in csv.DictReader(f)]
    if not rows:
        return float("nan")
    area, prev = 0.0, 0
    for s, r in rows:
        s = min(s, budget)
        area += r * (s - prev)
        prev = s
    area += rows[-1][1] * (budget - prev)
    return area / budget


def _loss_of(meta: dict[str, Any]) -> str:
    loss = meta["settings"].get("loss", "auto")
    if loss in (None, "auto"):  # runs from before the recipe recorded the resolved loss
        return "all-action" if meta["settings"].get("strategy") == "dual-coin" else "dqn"
    return str(loss)


def select(
    out: str | Path,
    envs: tuple[str, ...] = ENVS,
    name: str = "selection.md",
    exclude: frozenset[str] = frozenset(),
) -> str:
    """Applies the selection rule of ``benchmarks/results/coin_screen/README.md`` on
    ``envs``; returns the markdown table and verdict (also written to ``out/name``)."""
    import json
    import statistics

    out = Path(out)
    scores: dict[tuple[str, str], list[float]] = {}
    for meta_path in sorted((out / "runs").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        env, seed = meta["env_id"], int(meta["seed"])
        if env not in envs or seed not in SEEDS:
            continue
        key = (meta["strategy"], _loss_of(meta))
        auc = _auc(meta_path.with_suffix(".csv"), int(meta["settings"]["total_steps"]))
        lo, hi = NORMALISATION[env]
        scores.setdefault((key, env), []).append((auc - lo) / (hi - lo))
    # a strategy with no run on one of the screen's envs belongs to another screen
    keys = sorted(
        {k for k, _ in scores if k[0] not in exclude and all((k, e) in scores for e in envs)},
        key=lambda k: (k[1], k[0]),
    )

    def mean(key: tuple[str, str], env: str) -> float:
        v = scores.get((key, env), [])
        return statistics.fmean(v) if len(v) == len(SEEDS) else float("nan")

    def label(key: tuple[str, str]) -> str:
        return f"`{key[0]}` / {key[1]}"

    lines = [
        "| strategy / loss | " + " | ".join(envs) + " | mean | runs |",
        "|---|" + "---|" * (len(envs) + 2),
    ]
    complete = {}
    for k in keys:
        per_env = [mean(k, e) for e in envs]
        n = sum(len(scores.get((k, e), [])) for e in envs)
        complete[k] = n == len(envs) * len(SEEDS)
        overall = statistics.fmean(per_env) if complete[k] else float("nan")
        cells = " | ".join(f"{v:.3f}" for v in per_env)
        lines.append(f"| {label(k)} | {cells} | {overall:.3f} | {n} |")
    verdict, passing = [], []
    for k in keys:
        if k[0] not in CANDIDATES or not complete[k]:
            continue
        failed = []
        for base in BASELINES:
            b = (base, k[1])
            if not complete.get(b):
                failed.append(f"{label(b)} not finished")
                continue
            for e in envs:
                if mean(k, e) < mean(b, e) - MARGIN:
                    failed.append(f"below {label(b)} on {e} ({mean(k, e):.3f} vs {mean(b, e):.3f})")
        score = statistics.fmean(mean(k, e) for e in envs)
        if failed:
            verdict.append(f"- {label(k)} ({score:.3f}): does not pass: " + "; ".join(failed))
        else:
            verdict.append(f"- {label(k)} ({score:.3f}): passes")
            passing.append((score, k))
    if passing:
        best = max(passing)
        ties = [label(k) for sc, k in passing if best[0] - sc <= 0.02]
        verdict.append(
            f"\nHighest passing: {label(best[1])}; within 0.02 of it: {', '.join(ties)} "
            "(rule 3 takes the one with fewer new parts among these)."
        )
    else:
        verdict.append("\nNo candidate passes: the screen chooses no new default.")
    text = (
        "Mean normalised AUC over seeds " + ", ".join(map(str, SEEDS)) + " (training episodes, "
        "the suite's AUC and normalisation)\n\n"
        + "\n".join(lines)
        + "\n\n"
        + "\n".join(verdict)
        + "\n"
    )
    (out / name).write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    out = argv[argv.index("--out") + 1] if "--out" in argv else "benchmarks/results/coin_screen"
    if argv[:1] == ["select"]:
        own = {
            flag: frozenset(s for s, _ in SCREEN_FLAGS[flag] if s in CANDIDATES)
            for flag in SCREEN_ENVS
        }
        for flag, (envs, name) in SCREEN_ENVS.items():
            if flag in argv:  # that screen's candidates only, on its env set
                others = frozenset().union(*(v for f, v in own.items() if f != flag))
                print(select(out, envs, name, exclude=others))
                return 0
        # the later screens' candidates are judged on their own env sets
        print(select(out, exclude=frozenset().union(*own.values())))
        return 0
    if argv[:1] == ["import"]:
        names = import_runs(argv[1], out)
        print(f"imported {len(names)} runs into {out}/runs")
        return 0
    _register()
    from coinbench.suite_cli import main as suite_main

    if argv[:1] == ["run"] and "--strategies" not in argv:
        rest = argv[1:]
        queue, envs = QUEUE, ENVS
        for flag, later in SCREEN_FLAGS.items():
            if flag in rest:
                rest.remove(flag)
                queue = later
                envs = SCREEN_ENVS.get(flag, (ENVS, ""))[0]
        for strategy, loss in queue:
            code = suite_main(
                [
                    "run",
                    "--envs",
                    *envs,
                    "--seeds",
                    *map(str, SEEDS),
                    "--strategies",
                    strategy,
                    "--losses",
                    loss,
                    "--no-summary",
                    *rest,
                ],
                prog="python benchmarks/coin_screen.py",
            )
            if code:
                return code
        return 0
    return suite_main(argv, prog="python benchmarks/coin_screen.py")


if __name__ == "__main__":
    raise SystemExit(main())
