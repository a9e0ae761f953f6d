"""The ``torchrl-coin`` command line.

Exit codes: 0 success, 1 the job failed while running, 2 bad usage or input
(nothing was trained).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from torchrl_coin._cli_train import add_plot, add_train
from torchrl_coin._version import __version__

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


#: sub-commands that run the benchmark harness (``benchmarks/coinbench`` of a checkout of the
#: repository, not installed with the package): name -> (harness module, script, help)
FORWARDED = {
    "bridge": (
        "coinbench.bridge_cli",
        "bridge.py",
        "Figure 2: tabular strategies on the bridge problem",
    ),
    "table1": ("coinbench.table1", "table1.py", "Table 1 as visit counts on the bridge problem"),
    "bench": (
        "coinbench.suite_cli",
        "dqn_suite.py",
        "six-domain DQN benchmark (Figure 3): run/resume the sweep, summary, --quick",
    ),
}


def find_benchmarks(start: Path | None = None) -> Path | None:
    """The ``benchmarks/`` folder of a checkout: in ``start`` (default: the current
    directory) or a folder above it, else beside the package's source (an editable
    install); ``None`` when neither has the harness."""
    here = Path.cwd() if start is None else Path(start)
    candidates = [d / "benchmarks" for d in (here.resolve(), *here.resolve().parents)]
    candidates.append(Path(__file__).resolve().parents[1] / "benchmarks")
    for folder in candidates:
        if (folder / "coinbench" / "__init__.py").is_file():
            return folder
    return None


def _forward(name: str, argv: list[str]) -> int:
    """Runs a harness command's ``main(argv, prog=...)``; its own parser handles ``--help``
    and bad usage. Without a checkout: a one-line error and exit code 2."""
    import importlib

    module, script, _ = FORWARDED[name]
    folder = find_benchmarks()
    if folder is None:
        print(
            f"torchrl-coin {name}: the benchmark harness is not installed with the package; "
            f"run it from a checkout of the repository: python benchmarks/{script} "
            f"{' '.join(argv) or '--help'}",
            file=sys.stderr,
        )
        return EXIT_USAGE
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    try:
        return int(importlib.import_module(module).main(argv, prog=f"torchrl-coin {name}"))
    except SystemExit as stop:  # pragma: no cover - the harness's parsers return codes
        return int(stop.code or 0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torchrl-coin",
        description="COIN exploration for TorchRL: train agents, run the paper's benchmarks, plot.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_train(sub)
    add_plot(sub)
    for name, (_, script, help_text) in FORWARDED.items():
        sub.add_parser(
            name,
            help=f"{help_text}; needs a checkout of the repository (= python "
            f"benchmarks/{script}; see `torchrl-coin {name} --help`)",
        )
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
        return _forward(argv[0], argv[1:])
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
