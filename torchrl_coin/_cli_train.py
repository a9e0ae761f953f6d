"""The ``train`` sub-command of the ``torchrl-coin`` command line (``plot`` is in
:mod:`torchrl_coin._cli_plot`).

``train``'s settings are :class:`~torchrl_coin.training.DQNConfig`'s fields, generated
by :mod:`torchrl_coin._cli_args` (type, default, help and choices from the dataclass,
checked by ``DQNConfig.validate``); the other options say where the run writes.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path
from typing import Any

from torchrl_coin._cli_args import add_dataclass_arguments, dataclass_kwargs

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

#: the run folder's files
CSV, SUMMARY, CURVE, CHECKPOINT, LOGS = (
    "returns.csv",
    "summary.json",
    "curve.png",
    "checkpoint.ckpt",
    "logs",
)

#: the flag names the command line had before it was generated, kept as aliases
ALIASES = {"env_id": ["--env"], "total_steps": ["--steps"]}

LOGGERS = ("csv", "tensorboard", "wandb", "mlflow", "none")
#: what each logger needs installed: (module, the extra that installs it)
_LOGGER_NEEDS = {
    "tensorboard": ("tensorboard", "tensorboard"),
    "wandb": ("wandb", "wandb"),
    "mlflow": ("mlflow", "mlflow"),
}

EPILOG = f"""\
Each run writes into its own folder, OUT/<env>__<strategy>__<seed>__<YYYYmmdd-HHMMSS>
(CleanRL's naming): {CSV} (env_step, episode_return), {SUMMARY} (settings, COIN's
iterations, timing), {CURVE} (the learning curve with COIN's iterations and offset),
{LOGS}/ (the TorchRL logger's output) and {CHECKPOINT}, the state a run resumes from
(network, optimizer, the whole replay buffer: about 3.4 MB for the default CartPole
run, more with larger buffers or observations; --no-checkpoint writes none).
--resume continues the newest run folder of the same env, strategy and seed in OUT
(or the run folder or checkpoint given); --overwrite writes into
OUT/<env>__<strategy>__<seed>, replacing what is there. --window also sets
--min-episodes-between unless that is given.
"""


class _RemovedFlag(argparse.Action):
    """A removed option (hidden from ``--help``): a usage error naming the option that
    replaced it (``const``)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        parser.error(f"{option_string} was removed; use {self.const}")


def _fail(message: str) -> int:
    print(f"torchrl-coin train: error: {message}", file=sys.stderr)
    return EXIT_USAGE


def add_train(sub: argparse._SubParsersAction) -> None:
    from torchrl_coin.training import DQNConfig

    p = sub.add_parser(
        "train",
        help="train one DQN agent (CSV of episode returns, PNG curve, JSON summary, logs)",
        description="Train one DQN agent with dual-COIN or a baseline exploration strategy.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    settings = p.add_argument_group("training settings (DQNConfig's fields)")
    add_dataclass_arguments(settings, DQNConfig, aliases=ALIASES, skip={"extra"})
    settings.add_argument(
        "--plain-offset",
        dest="terminal",
        action="store_const",
        const="plain",
        default=argparse.SUPPRESS,
        help="same as --terminal plain: the paper's plain r - B",
    )
    # the flags of DQNConfig's removed terminal_correction
    for flag, now in (
        ("--terminal-correction", "--terminal closed-form"),
        ("--no-terminal-correction", "--terminal plain (or --plain-offset)"),
    ):
        settings.add_argument(flag, nargs=0, action=_RemovedFlag, const=now, help=argparse.SUPPRESS)
    out = p.add_argument_group("where the run writes")
    out.add_argument(
        "--out", default="results", help="folder of the run folders (default: results)"
    )
    out.add_argument(
        "--overwrite",
        action="store_true",
        help="write into OUT/<env>__<strategy>__<seed> (no time stamp), replacing its files",
    )
    out.add_argument(
        "--resume",
        nargs="?",
        const=True,
        default=False,
        metavar="RUN",
        help="continue the newest matching run folder in OUT, or the run folder or checkpoint "
        "RUN (same settings); the result is that of an uninterrupted run",
    )
    out.add_argument(
        "--checkpoint", default=None, help=f"checkpoint file (default: <run folder>/{CHECKPOINT})"
    )
    out.add_argument(
        "--checkpoint-every",
        type=int,
        default=10_000,
        help="env steps between checkpoints, written at the next episode end (default: 10000)",
    )
    out.add_argument("--no-checkpoint", action="store_true", help="write no checkpoint")
    out.add_argument(
        "--logger",
        default="csv",
        choices=LOGGERS,
        help="TorchRL logger for returns, losses and COIN's state, into <run folder>/logs "
        "(tensorboard, wandb, mlflow: pip install 'torchrl-coin[<name>]'; default: csv)",
    )
    out.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar (default: only when stderr is a terminal)",
    )
    p.set_defaults(func=cmd_train)


def run_name(env_id: str, strategy: str, seed: int) -> str:
    """``<env>__<strategy>__<seed>``, the prefix of a run folder's name."""
    return f"{env_id.replace('/', '-')}__{strategy}__{seed}"


def fresh_run_dir(out: Path, name: str) -> Path:
    """``out/<name>__<YYYYmmdd-HHMMSS>``, with ``-2``, ``-3``, ... if that exists."""
    base = out / f"{name}__{time.strftime('%Y%m%d-%H%M%S')}"
    path, i = base, 1
    while path.exists():
        i += 1
        path = base.with_name(f"{base.name}-{i}")
    return path


def newest_run_dir(out: Path, name: str) -> Path | None:
    """The matching run folder in ``out`` whose checkpoint was written last (or ``None``)."""
    if not out.is_dir():
        return None
    found = [
        d
        for d in out.iterdir()
        if d.is_dir()
        and (d.name == name or d.name.startswith(name + "__"))
        and (d / CHECKPOINT).is_file()
    ]
    return max(found, key=lambda d: (d / CHECKPOINT).stat().st_mtime, default=None)


def _check_logger(kind: str) -> str | None:
    """An error message if the logger's package is not installed, else ``None``."""
    if kind not in _LOGGER_NEEDS:
        return None
    import importlib.util

    module, extra = _LOGGER_NEEDS[kind]
    if importlib.util.find_spec(module) is None:
        return (
            f"--logger {kind} needs the {module!r} package: pip install 'torchrl-coin[{extra}]' "
            "(or use --logger csv)"
        )
    return None


def _with_flags(message: str) -> str:
    """``DQNConfig: <field> ...`` prefixed with the field's command-line flags."""
    match = re.match(r"DQNConfig: (\w+)", message)
    if match is None:
        return message
    name = match.group(1)
    flags = ["--" + name.replace("_", "-"), *ALIASES.get(name, ())]
    return f"{' / '.join(flags)}: {message}"


def _config(args: argparse.Namespace):
    from torchrl_coin.training import DQNConfig

    fields = dataclass_kwargs(args, DQNConfig)
    if "window" in fields and "min_episodes_between" not in fields:
        fields["min_episodes_between"] = fields["window"]
    config = DQNConfig(**fields)
    config.validate()
    return config


def cmd_train(args: argparse.Namespace) -> int:
    from torchrl_coin.checkpoint import CheckpointError
    from torchrl_coin.results import write_episode_csv, write_json
    from torchrl_coin.training import config_dict, make_env, train_dqn

    try:
        config = _config(args)
    except ValueError as err:
        return _fail(_with_flags(str(err)))
    if args.checkpoint_every < 1:
        return _fail(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    if args.resume and args.no_checkpoint:
        return _fail("--resume and --no-checkpoint exclude each other")
    if args.resume and args.overwrite:
        return _fail("--resume and --overwrite exclude each other")
    problem = _check_logger(args.logger)
    if problem:
        return _fail(problem)
    try:
        make_env(config.env_id).close()  # an unknown id, a missing extra, continuous actions
    except ValueError as err:
        return _fail(str(err))
    out = Path(args.out)
    name = run_name(config.env_id, config.strategy, config.seed)
    run_dir: Path | None
    ckpt: Path | None
    if args.resume:
        given = None if args.resume is True else Path(args.resume)
        if given is not None and given.is_file():
            run_dir, ckpt = given.parent, given
        else:
            run_dir = given if given is not None else newest_run_dir(out, name)
            ckpt = Path(args.checkpoint) if args.checkpoint else None
            if run_dir is not None and ckpt is None:
                ckpt = run_dir / CHECKPOINT
        if run_dir is None or ckpt is None or not ckpt.is_file():
            where = str(given) if given is not None else f"{out}/{name}__*"
            return _fail(
                f"--resume, but there is no checkpoint at {where!r}; run without --resume "
                "to start, or pass --resume <run folder or checkpoint>."
            )
    else:
        run_dir = out / name if args.overwrite else fresh_run_dir(out, name)
        ckpt = None if args.no_checkpoint else Path(args.checkpoint or run_dir / CHECKPOINT)
    logger = None
    if args.logger != "none":
        from torchrl.record.loggers import get_logger

        logger = get_logger(args.logger, logger_name=str(run_dir / LOGS), experiment_name=name)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    print(f"{name}: writing to {run_dir}/", flush=True)
    try:
        result = train_dqn(
            config,
            progress=progress,
            checkpoint_path=ckpt,
            checkpoint_every=args.checkpoint_every,
            resume=bool(args.resume),
            logger=logger,
        )
    except CheckpointError as err:
        return _fail(str(err))
    write_episode_csv(run_dir / CSV, result.episode_steps, result.episode_returns)
    summary: dict[str, Any] = {
        "run": run_dir.name,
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
    note = coin_note(config.strategy, result.iterations, result.final_offset)
    if note is not None:
        summary["coin_note"] = note
    write_json(run_dir / SUMMARY, summary)
    try:
        from torchrl_coin.training.plots import RunCurve, plot_runs

        curve = RunCurve(result.episode_steps, result.episode_returns, result.coin_history)
        plot_runs(
            run_dir / CURVE,
            {config.strategy: curve},
            title=f"{config.env_id} (seed {config.seed})",
        )
    except ImportError as err:
        print(f"torchrl-coin train: {err}; skipped {run_dir / CURVE}", file=sys.stderr)
    print(
        f"{name}: {summary['episodes']} episodes, last-10 mean return "
        f"{summary['last10_mean_return']:.1f}, COIN iterations {result.iterations}, "
        f"offset {result.final_offset:.3f}, {result.steps_per_second:.0f} steps/s "
        f"-> {run_dir}/"
    )
    if note is not None:
        print(f"{name}: note: {note}")
    return EXIT_OK


def coin_note(strategy: str, iterations: int, offset: float) -> str | None:
    """What a run's summary says when its COIN controller never iterated (``None`` for a
    strategy without a controller, or a run with iterations).

    Examples:
        >>> coin_note("dual-coin-egreedy", 0, 1.0)[:45]
        'no COIN iteration happened: the offset stayed'
        >>> coin_note("egreedy", 0, 0.0) is None, coin_note("dual-coin", 2, 1.5) is None
        (True, True)
    """
    if not strategy.startswith("dual-coin") or iterations > 0:
        return None
    return (
        f"no COIN iteration happened: the offset stayed at its start (B = {offset:.3f}), so "
        "this run measured the optimistic start, not continual optimism (the trigger waits "
        "for learning and settled TD errors; docs/defaults.rst)"
    )
