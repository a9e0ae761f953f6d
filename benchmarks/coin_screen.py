"""Screening of dual-COIN default candidates under the six-domain suite's protocol.

Each candidate is a set of ``DQNConfig`` fields registered as a strategy of the suite
(``benchmarks/dqn_suite.py``: same ``COMMON`` settings, budgets, evaluation schedule,
statistics and run files), with the loss form written into the strategy (``@aa``: the
all-action loss at weight 0.3; ``@dqn``: TorchRL's ``DQNLoss``), so that a candidate
is compared with ``greedy`` and ``egreedy`` *with the same loss*. The candidates, the
queue order and the selection rule are fixed in ``benchmarks/results/coin_screen/README.md``
before the runs.

Usage (from the repository root, resumable: a finished run is never redone)::

    python benchmarks/coin_screen.py run --out benchmarks/results/coin_screen
    python benchmarks/coin_screen.py summary --out benchmarks/results/coin_screen
    python benchmarks/coin_screen.py select --out benchmarks/results/coin_screen
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

AA: dict[str, Any] = {"loss": "all-action", "other_actions_weight": 0.3}
DQN: dict[str, Any] = {"loss": "dqn"}

#: the converged trigger and the task-scaled optimism shared by every COIN candidate
_COIN: dict[str, Any] = {
    "strategy": "dual-coin",
    "trigger": "converged",
    "bonus_rule": "scaled",
    "bonus_fraction": 0.5,
    "initial_fraction": 1.0,
}

#: name -> DQNConfig fields; the order is the queue's order
CANDIDATES: dict[str, dict[str, Any]] = {
    "coin-absorbing@aa": {**_COIN, "terminal": "absorbing", **AA},
    "greedy@aa": {"strategy": "greedy", **AA},
    "egreedy@aa": {"strategy": "egreedy", **AA},
    "coin-plain@aa": {**_COIN, "terminal": "plain", **AA},
    "coin-closed@aa": {**_COIN, "terminal": "closed-form", **AA},
    "coin-absorbing@dqn": {**_COIN, "terminal": "absorbing", **DQN},
    "greedy@dqn": {"strategy": "greedy", **DQN},
    "coin-absorbing-once@aa": {**_COIN, "trigger": "converged-once", "terminal": "absorbing", **AA},
    "coin-absorbing-return@aa": {
        **_COIN,
        "terminal": "absorbing",
        "scale_basis": "return",
        **AA,
    },
}

#: the screening envs and seeds (selection seeds only)
ENVS = ("CartPole-v1", "MiniGrid-Empty-Random-6x6-v0")
SEEDS = (0, 1)


def _register() -> Any:
    from torchrl_coin.bench import dqn_suite

    dqn_suite.STRATEGIES.update(CANDIDATES)
    dqn_suite.ALL_STRATEGIES.update(CANDIDATES)
    return dqn_suite


#: the suite's per-env normalisation (``random``, ``threshold``), fixed before any result
NORMALISATION: dict[str, tuple[float, float]] = {
    "CartPole-v1": (25.0, 475.0),
    "MiniGrid-Empty-Random-6x6-v0": (0.22, 0.9),
}
#: the par margin of the selection rule, in normalised units
MARGIN = 0.1
#: the baselines each candidate must not fall behind, by loss suffix
BASELINES: dict[str, tuple[str, str]] = {
    "aa": ("greedy@aa", "egreedy@aa"),
    "dqn": ("greedy@dqn", "egreedy"),
}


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


def select(out: str | Path) -> str:
    """Applies the selection rule of ``benchmarks/results/coin_screen/README.md``; returns
    the markdown table and verdict (also written to ``out/selection.md``)."""
    import json
    import statistics

    out = Path(out)
    scores: dict[tuple[str, str], list[float]] = {}
    for meta_path in sorted((out / "runs").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        env, strategy, seed = meta["env_id"], meta["strategy"], int(meta["seed"])
        if env not in NORMALISATION or seed not in SEEDS:
            continue
        auc = _auc(meta_path.with_suffix(".csv"), int(meta["settings"]["total_steps"]))
        lo, hi = NORMALISATION[env]
        scores.setdefault((strategy, env), []).append((auc - lo) / (hi - lo))
    strategies = sorted({s for s, _ in scores}, key=lambda s: (s.split("@")[-1], s))
    lines = [
        "| strategy | " + " | ".join(ENVS) + " | mean | runs |",
        "|---|" + "---|" * (len(ENVS) + 2),
    ]

    def mean(strategy: str, env: str) -> float:
        v = scores.get((strategy, env), [])
        return statistics.fmean(v) if len(v) == len(SEEDS) else float("nan")

    complete = {}
    for s in strategies:
        per_env = [mean(s, e) for e in ENVS]
        n = sum(len(scores.get((s, e), [])) for e in ENVS)
        ok = n == len(ENVS) * len(SEEDS)
        complete[s] = ok
        overall = statistics.fmean(per_env) if ok else float("nan")
        cells = " | ".join(f"{v:.3f}" for v in per_env)
        lines.append(f"| `{s}` | {cells} | {overall:.3f} | {n} |")
    verdict = []
    passing = []
    for s in strategies:
        if not s.startswith("coin-") or not complete[s]:
            continue
        loss = s.split("@")[-1]
        failed = []
        for base in BASELINES[loss]:
            if not complete.get(base):
                failed.append(f"`{base}` not finished")
                continue
            for e in ENVS:
                if mean(s, e) < mean(base, e) - MARGIN:
                    failed.append(
                        f"below `{base}` on {e} ({mean(s, e):.3f} vs {mean(base, e):.3f})"
                    )
        score = statistics.fmean(mean(s, e) for e in ENVS)
        if failed:
            verdict.append(f"- `{s}` ({score:.3f}): does not pass: " + "; ".join(failed))
        else:
            verdict.append(f"- `{s}` ({score:.3f}): passes")
            passing.append((score, s))
    if passing:
        best = max(passing)[1]
        verdict.append(
            f"\nChosen by the rule: `{best}` (ties within 0.02 go to the simpler one: check)."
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
    (out / "selection.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["select"]:
        out = argv[argv.index("--out") + 1] if "--out" in argv else "benchmarks/results/coin_screen"
        print(select(out))
        return 0
    suite = _register()
    if argv and argv[0] == "run":
        rest = argv[1:]
        if "--envs" not in rest:
            rest += ["--envs", *ENVS]
        if "--strategies" not in rest:
            rest += ["--strategies", *CANDIDATES]
        if "--seeds" not in rest:
            rest += ["--seeds", *map(str, SEEDS)]
        argv = ["run", *rest]
    return suite.main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
