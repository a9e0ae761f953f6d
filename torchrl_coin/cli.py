"""The ``torchrl-coin`` command line.

Exit codes: 0 success, 1 the job failed while running, 2 bad usage or input
(nothing was trained).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torchrl_coin._cli_train import add_plot, add_train

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


#: sub-commands whose arguments belong to a benchmark module's own parser
FORWARDED = {
    "bridge": ("torchrl_coin.bench.bridge", "Figure 2: tabular strategies on the bridge problem"),
    "table1": ("torchrl_coin.bench.table1", "Table 1 as visit counts on the bridge problem"),
    "bench": (
        "torchrl_coin.bench.dqn_suite",
        "six-domain DQN benchmark (Figure 3): run/resume the sweep, summary, --quick",
    ),
}


def _forward(module: str, argv: list[str]) -> int:
    """Runs a benchmark module's ``main(argv)``; its own parser handles ``--help`` and errors.

    A ``main`` that returns an int returns an exit code; any other result means success.
    """
    import importlib

    try:
        result = importlib.import_module(module).main(argv)
    except SystemExit as stop:  # argparse: 0 for --help, 2 for bad usage
        return int(stop.code or 0)
    return result if isinstance(result, int) and not isinstance(result, bool) else EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torchrl-coin",
        description="COIN exploration for TorchRL: train agents, run the paper's benchmarks, plot.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_train(sub)
    add_plot(sub)
    for name, (_, help_text) in FORWARDED.items():
        sub.add_parser(name, help=f"{help_text} (see `torchrl-coin {name} --help`)")
    return parser


def _quiet() -> None:
    """TorchRL's deprecation chatter is not for the command line's users."""
    import os
    import warnings

    os.environ.setdefault("RL_WARNINGS", "False")
    warnings.filterwarnings("ignore", category=FutureWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*target network updater.*")


def main(argv: Sequence[str] | None = None) -> int:
    _quiet()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in FORWARDED:
        return _forward(FORWARDED[argv[0]][0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
