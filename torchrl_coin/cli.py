"""The ``torchrl-coin`` command line.

Exit codes: 0 success, 1 the job failed while running, 2 bad usage or input
(nothing was trained).

The command runs only installed code. The benchmark harness is not installed with the
package; a checkout of the repository runs it as ``python benchmarks/bridge.py``,
``python benchmarks/table1.py`` and ``python benchmarks/dqn_suite.py``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from torchrl_coin._cli_plot import add_plot
from torchrl_coin._cli_train import add_train
from torchrl_coin._version import __version__

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

#: the benchmark harness's commands (in a checkout, not installed): name -> script
HARNESS_SCRIPTS = {"bridge": "bridge.py", "table1": "table1.py", "bench": "dqn_suite.py"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torchrl-coin",
        description="COIN exploration for TorchRL: train agents, plot their learning curves.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_train(sub)
    add_plot(sub)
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
    if argv and argv[0] in HARNESS_SCRIPTS:
        print(
            f"torchrl-coin: {argv[0]!r} is not a command of the installed package; the "
            "benchmark harness runs from a checkout of the repository: python "
            f"benchmarks/{HARNESS_SCRIPTS[argv[0]]} {' '.join(argv[1:]) or '--help'}",
            file=sys.stderr,
        )
        return EXIT_USAGE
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
