"""The ``plot`` sub-command of the ``torchrl-coin`` command line: the learning curves of
several runs (the run folders ``train`` writes, or their CSV / JSON files) in one PNG."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from torchrl_coin._cli_train import CSV, EXIT_OK, EXIT_USAGE, SUMMARY


def add_plot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot",
        help="plot learning curves of several runs (run folders, CSV or JSON files)",
        description="Plot the learning curves of several runs in one PNG, each labelled by "
        "its run folder's name (or its file's name when it has no run folder); COIN's "
        "iterations and offsets are drawn where the run's summary.json has them.",
    )
    p.add_argument(
        "runs",
        nargs="+",
        metavar="RUN",
        help=f"a run folder (with {CSV}), a CSV with env_step and episode_return columns, "
        f"or a run's {SUMMARY}",
    )
    p.add_argument("--out", default="curves.png", help="PNG to write (default: curves.png)")
    p.add_argument("--title", default="", help="figure title")
    p.add_argument("--window", type=int, default=10, help="smoothing window (default: 10)")
    p.set_defaults(func=cmd_plot)


def _plot_error(message: str) -> int:
    print(f"torchrl-coin plot: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def _read_run(path: Path) -> tuple[str, Any]:
    """``(label, RunCurve)`` of a run folder, a returns CSV or a summary JSON."""
    from torchrl_coin.results import read_episode_csv
    from torchrl_coin.training.plots import RunCurve

    if path.is_dir():
        folder, csv, summary = path, path / CSV, path / SUMMARY
    elif path.suffix == ".json":
        folder, csv, summary = path.parent, path.parent / CSV, path
    else:
        folder, csv = path.parent, path
        summary = path.parent / SUMMARY if path.name == CSV else path.with_suffix(".json")
    if not csv.is_file():
        raise ValueError(f"no episode CSV at {str(csv)!r}")
    steps, returns = read_episode_csv(csv)
    history: list = []
    if summary.is_file():
        try:
            history = json.loads(summary.read_text()).get("coin_history") or []
        except (json.JSONDecodeError, AttributeError):
            history = []
    # a run's files are named by the folder; older runs by the file
    label = folder.name if csv.name == CSV else csv.stem
    return label, RunCurve(steps, returns, history)


def cmd_plot(args: argparse.Namespace) -> int:
    if args.window < 1:
        return _plot_error(f"--window must be >= 1, got {args.window}")
    runs: dict[str, Any] = {}
    for name in args.runs:
        path = Path(name)
        if not path.exists():
            return _plot_error(f"no such run folder or file {name!r}")
        try:
            label, curve = _read_run(path)
        except ValueError as err:
            return _plot_error(str(err))
        unique, i = label, 1
        if unique in runs:  # two runs of the same name are two curves
            unique = label = f"{path.resolve().parent.name}/{label}"
        while unique in runs:
            i += 1
            unique = f"{label} ({i})"
        runs[unique] = curve
    from torchrl_coin.training.plots import plot_runs

    try:
        plot_runs(args.out, runs, title=args.title, window=args.window)
    except ImportError as err:
        return _plot_error(str(err))
    print(f"wrote {args.out} ({len(runs)} runs: {', '.join(runs)})")
    return EXIT_OK
