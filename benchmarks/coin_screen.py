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


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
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
