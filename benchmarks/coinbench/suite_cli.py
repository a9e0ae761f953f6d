"""The six-domain suite's command line: ``python benchmarks/dqn_suite.py run|summary ...``."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from coinbench.paths import fresh_out, prepare_out
from coinbench.protocol import (
    ENVS,
    LOSSES,
    QUICK,
    RESULTS_DIR,
    STRATEGIES,
    VALUE_FAMILY,
    SuiteError,
)
from coinbench.report import SMOKE_TEST

__all__ = ["build_parser", "main"]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _budget_override(text: str) -> tuple[str, int]:
    env, sep, steps = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected ENV=STEPS, got {text!r}")
    try:
        n = int(steps.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"steps must be an integer in {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"steps must be >= 1 in {text!r}")
    return env, n


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The suite's argument parser (``run`` and ``summary``); ``prog`` names the command."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Six-domain DQN benchmark (paper Section 5.2): dual-COIN vs baselines, "
        "every strategy with each loss form.",
    )
    sub = parser.add_subparsers(dest="cmd", metavar="COMMAND")
    r = sub.add_parser(
        "run",
        help="run (or resume) the sweep, then write the summary",
        description="Run or resume env x strategy x loss x seed; finished runs (JSON present) "
        "are skipped.",
    )
    r.add_argument(
        "--envs", nargs="+", default=list(ENVS), help=f"default: all of {', '.join(ENVS)}"
    )
    r.add_argument(
        "--strategies",
        nargs="+",
        default=list(STRATEGIES),
        help=f"default: all of {', '.join(STRATEGIES)}; also: {', '.join(VALUE_FAMILY)} "
        "(the value-family variants; run them into their own --out)",
    )
    r.add_argument(
        "--losses",
        nargs="+",
        default=list(LOSSES),
        help="loss forms, each strategy runs with each: 'dqn' (TorchRL's DQNLoss), "
        f"'all-action' (AllActionDQNLoss, weight 0.3) (default: {' '.join(LOSSES)})",
    )
    r.add_argument("--seeds", nargs="+", type=int, default=None, help="default: 0 1 2 3 4")
    r.add_argument("--workers", type=int, default=2, help="processes at a time (default: 2)")
    r.add_argument(
        "--out",
        default=None,
        help="output folder; resumes the runs already there (default: a fresh "
        f"runs/bench/dqn_suite-<timestamp>; the committed results: --out {RESULTS_DIR})",
    )
    r.add_argument(
        "--budget-scale",
        type=float,
        default=1.0,
        help="multiply every env's budget (default: 1; recorded in each run's JSON)",
    )
    r.add_argument(
        "--budget",
        type=_budget_override,
        action="append",
        default=[],
        metavar="ENV=STEPS",
        help="one env's budget in env steps (repeatable; overrides --budget-scale)",
    )
    r.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke test, not a verdict: {QUICK['budget']} steps, seed 0, every env x "
        "strategy x loss; fails if any job fails",
    )
    r.add_argument("--no-summary", action="store_true", help="skip the summary after the runs")
    s = sub.add_parser("summary", help="tables, claims and plots from the finished runs")
    s.add_argument(
        "--out",
        required=True,
        help=f"the sweep's folder (e.g. {RESULTS_DIR}); its summary files are rewritten",
    )
    s.add_argument("--no-plots", action="store_true", help="tables only")
    return parser


def _check_outputs(out: Path, names: Sequence[str], written: Mapping[str, Path]) -> list[str]:
    from coinbench.runner import read_eval_csv

    problems = []
    for name in names:
        for suffix in (".csv", "_eval.csv", ".json"):
            if not (out / "runs" / f"{name}{suffix}").is_file():
                problems.append(f"missing runs/{name}{suffix}")
        p = out / "runs" / f"{name}_eval.csv"
        if p.is_file() and not read_eval_csv(p)[0]:
            problems.append(f"no evaluation in runs/{name}_eval.csv")
    for key, path in written.items():
        if not path.is_file():
            problems.append(f"missing {key}")
    return problems


def main(argv: Sequence[str] | None = None, *, prog: str | None = None) -> int:
    """Command line; returns 0 (ok), 1 (a run or a check failed) or 2 (bad usage)."""
    parser = build_parser(prog)
    name = parser.prog
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as stop:  # --help: 0; bad usage: 2 (argparse printed why)
        return int(stop.code or 0)
    if args.cmd is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        if args.cmd == "summary":
            from coinbench.summary import write_summary

            if not (Path(args.out) / "runs").is_dir():
                raise SuiteError(f"no runs/ folder under {args.out!r}; give the sweep's --out")
            written = write_summary(args.out, plots=not args.no_plots)
            print(Path(written["summary.md"]).read_text())
            return EXIT_OK
        return _cmd_run(args, name)
    except (SuiteError, OSError) as err:
        print(f"{name}: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{name}: interrupted (finished runs are kept; run again to resume)", file=sys.stderr)
        return EXIT_FAILED


def _cmd_run(args: argparse.Namespace, name: str) -> int:
    from coinbench.runner import run_sweep
    from coinbench.summary import write_summary

    if args.quick and (args.budget or args.budget_scale != 1.0):
        raise SuiteError("--quick has its own budgets; drop --budget/--budget-scale")
    out = (
        Path(args.out) if args.out else fresh_out("dqn_suite-quick" if args.quick else "dqn_suite")
    )
    seeds = (
        args.seeds
        if args.seeds is not None
        else (list(QUICK["seeds"]) if args.quick else [0, 1, 2, 3, 4])
    )
    t0 = time.perf_counter()
    finished, failed = run_sweep(
        prepare_out(out) if args.out else out,
        args.envs,
        args.strategies,
        seeds,
        losses=args.losses,
        workers=args.workers,
        budget_scale=args.budget_scale,
        budget_overrides=dict(args.budget),
        quick=args.quick,
    )
    code = EXIT_FAILED if failed else EXIT_OK
    if failed:
        print(f"{name}: {len(failed)} run(s) failed: {', '.join(failed)}", file=sys.stderr)
    written: dict[str, Path] = {}
    if not args.no_summary and finished:
        written = write_summary(out)
        print(f"summary: {written['summary.md']}")
    if args.quick:
        problems = [f"run failed: {n}" for n in failed] + _check_outputs(out, finished, written)
        if args.no_summary:
            problems = [
                p for p in problems if p.startswith(("run failed", "missing runs", "no eval"))
            ]
        took = time.perf_counter() - t0
        if problems:
            print(f"{name} --quick FAILED:\n  " + "\n  ".join(problems), file=sys.stderr)
            return EXIT_FAILED
        print(
            f"{name} --quick ({SMOKE_TEST}): {len(finished)} jobs trained and written in "
            f"{took:.0f}s -> {out}"
        )
    return code
