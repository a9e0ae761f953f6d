"""The ``torchrl-coin`` command line.

Exit codes: 0 success, 1 the job failed while running, 2 bad usage or input
(nothing was trained).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _bonus_rule(text: str) -> str | float:
    try:
        return float(text)
    except ValueError:
        if text not in ("paper", "reference"):
            raise argparse.ArgumentTypeError(
                f"bonus rule must be 'paper', 'reference' or a number, got {text!r}"
            ) from None
        return text


def _add_train(sub: argparse._SubParsersAction) -> None:
    from torchrl_coin.training import LOSSES, STRATEGIES

    p = sub.add_parser(
        "train",
        help="train one DQN agent (CSV of episode returns, PNG curve, JSON summary)",
        description="Train one DQN agent with dual-COIN or a baseline exploration strategy.",
    )
    p.add_argument("--env", default="CartPole-v1", help="Gymnasium env id (default: CartPole-v1)")
    p.add_argument("--strategy", default="dual-coin", choices=STRATEGIES, help="default: dual-coin")
    p.add_argument("--steps", type=int, default=50_000, help="env steps (default: 50000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument(
        "--trigger",
        default="one-shot",
        choices=("one-shot", "dispersion"),
        help="COIN trigger: 'one-shot' (one iteration once the returns are stable) or "
        "'dispersion' (an iteration every time they are) (default: one-shot)",
    )
    p.add_argument(
        "--bonus-rule",
        type=_bonus_rule,
        default="reference",
        help="'reference' (the authors' rule), 'paper' (b_dual) or a constant (default: reference)",
    )
    p.add_argument(
        "--loss",
        default="auto",
        choices=LOSSES,
        help="'dqn': TorchRL's DQNLoss; 'all-action': untaken actions regressed to the "
        "target network too, as the authors' code; 'auto': all-action for dual-coin, dqn "
        "for the other strategies (default: auto)",
    )
    p.add_argument(
        "--other-actions-weight",
        type=float,
        default=0.3,
        help="all-action loss: weight of the untaken actions' term (0: DQNLoss's gradient, "
        "1: the authors' loss; default: 0.3)",
    )
    p.add_argument(
        "--plain-offset",
        action="store_true",
        help="the paper's plain r - B instead of the terminal-consistent offset",
    )
    p.add_argument(
        "--dispersion-threshold",
        type=float,
        default=0.05,
        help="dispersion trigger: std/|mean| of the window's returns below this (default: 0.05)",
    )
    p.add_argument(
        "--window",
        type=int,
        default=10,
        help="dispersion trigger: episodes in the window, and between iterations (default: 10)",
    )
    p.add_argument(
        "--hidden",
        type=int,
        nargs="+",
        default=[256, 256],
        help="hidden layer sizes of the Q-network (default: 256 256)",
    )
    p.add_argument(
        "--learning-starts",
        type=int,
        default=1000,
        help="env steps before the first update (default: 1000)",
    )
    p.add_argument(
        "--frames-per-batch",
        type=int,
        default=1,
        help="frames collected between rounds of updates, same update ratio (default: 1)",
    )
    p.add_argument(
        "--checkpoint",
        default=None,
        help="checkpoint file (default: <out>/<env>__<strategy>__<seed>.ckpt)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=10_000,
        help="env steps between checkpoints, written at the next episode end (default: 10000)",
    )
    p.add_argument("--no-checkpoint", action="store_true", help="write no checkpoint")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from the checkpoint (same settings); the result is that of an "
        "uninterrupted run",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from torchrl_coin.checkpoint import CheckpointError
    from torchrl_coin.results import plot_curves, write_episode_csv, write_json
    from torchrl_coin.training import DQNConfig, config_dict, make_env, train_dqn

    for flag, value, low in (
        ("--steps", args.steps, 1),
        ("--checkpoint-every", args.checkpoint_every, 1),
        ("--learning-starts", args.learning_starts, 0),
        ("--frames-per-batch", args.frames_per_batch, 1),
        ("--window", args.window, 1),
    ):
        if value < low:
            print(f"torchrl-coin train: {flag} must be >= {low}, got {value}", file=sys.stderr)
            return EXIT_USAGE
    if any(h < 1 for h in args.hidden):
        print(
            f"torchrl-coin train: --hidden sizes must be >= 1, got {args.hidden}", file=sys.stderr
        )
        return EXIT_USAGE
    if args.resume and args.no_checkpoint:
        print(
            "torchrl-coin train: --resume and --no-checkpoint exclude each other", file=sys.stderr
        )
        return EXIT_USAGE
    try:
        make_env(args.env).close()  # fail fast on an unknown id or a missing extra
    except ValueError as err:
        print(f"torchrl-coin train: {err}", file=sys.stderr)
        return EXIT_USAGE
    config = DQNConfig(
        env_id=args.env,
        strategy=args.strategy,
        total_steps=args.steps,
        seed=args.seed,
        trigger=args.trigger,
        bonus_rule=args.bonus_rule,
        terminal_correction=not args.plain_offset,
        loss=args.loss,
        other_actions_weight=args.other_actions_weight,
        hidden=tuple(args.hidden),
        learning_starts=args.learning_starts,
        frames_per_batch=args.frames_per_batch,
        dispersion_threshold=args.dispersion_threshold,
        window=args.window,
        min_episodes_between=args.window,
    )
    try:
        config.validate()  # every other bad value (e.g. --dispersion-threshold) before a run
    except ValueError as err:
        print(f"torchrl-coin train: {err}", file=sys.stderr)
        return EXIT_USAGE
    name = f"{args.env}__{args.strategy}__{args.seed}"
    ckpt = None if args.no_checkpoint else Path(args.checkpoint or Path(args.out) / f"{name}.ckpt")
    if args.resume and not ckpt.is_file():
        print(
            f"torchrl-coin train: --resume, but there is no checkpoint at {str(ckpt)!r}; "
            "run without --resume to start, or pass --checkpoint <file>.",
            file=sys.stderr,
        )
        return EXIT_USAGE
    try:
        result = train_dqn(
            config,
            progress=not args.no_progress,
            checkpoint_path=ckpt,
            checkpoint_every=args.checkpoint_every,
            resume=args.resume,
        )
    except CheckpointError as err:
        print(f"torchrl-coin train: {err}", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out)
    write_episode_csv(out / f"{name}.csv", result.episode_steps, result.episode_returns)
    summary = {
        "config": config_dict(config),
        "episodes": len(result.episode_returns),
        "last10_mean_return": result.last_mean(10),
        "coin_iterations": result.iterations,
        "final_offset": result.final_offset,
        "coin_history": [list(h) for h in result.coin_history],
        "wall_time_s": result.wall_time,
        "steps_per_s": result.steps_per_second,
        "resumed_at": result.resumed_at,
        "resumed_exact": result.resumed_exact,
        "checkpoint": str(ckpt) if ckpt is not None else None,
    }
    write_json(out / f"{name}.json", summary)
    png = out / f"{name}.png"
    try:
        plot_curves(
            png,
            {args.strategy: (result.episode_steps, result.episode_returns)},
            title=f"{args.env} (seed {args.seed})",
        )
    except ImportError as err:
        print(f"torchrl-coin train: {err}; skipped {png}", file=sys.stderr)
    print(
        f"{name}: {summary['episodes']} episodes, last-10 mean return "
        f"{summary['last10_mean_return']:.1f}, COIN iterations {result.iterations}, "
        f"offset {result.final_offset:.3f}, {result.steps_per_second:.0f} steps/s -> {out}/"
    )
    return EXIT_OK


def _add_plot(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="plot learning curves from episode-return CSVs")
    p.add_argument("csv", nargs="+", help="CSV files with env_step and episode_return columns")
    p.add_argument("--out", default="curves.png", help="PNG to write (default: curves.png)")
    p.add_argument("--title", default="", help="figure title")
    p.add_argument("--window", type=int, default=10, help="smoothing window (default: 10)")
    p.set_defaults(func=_cmd_plot)


def _cmd_plot(args: argparse.Namespace) -> int:
    from torchrl_coin.results import plot_curves, read_episode_csv

    curves = {}
    for name in args.csv:
        path = Path(name)
        if not path.is_file():
            print(f"torchrl-coin plot: no such file {name!r}", file=sys.stderr)
            return EXIT_USAGE
        try:
            curves[path.stem] = read_episode_csv(path)
        except ValueError as err:
            print(f"torchrl-coin plot: {err}", file=sys.stderr)
            return EXIT_USAGE
    plot_curves(args.out, curves, title=args.title, window=max(1, args.window))
    print(f"wrote {args.out}")
    return EXIT_OK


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
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_train(sub)
    _add_plot(sub)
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
