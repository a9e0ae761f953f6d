"""Where the DQN loop's time goes: CPU microseconds per env step of each call, COIN vs epsilon-greedy.

``train_dqn`` runs with the recommended COIN configuration (``DQNConfig()``'s strategy)
and with epsilon-greedy, alternately, same seed and settings; each call the loop makes
per step (``rb.extend``, ``rb.sample``, the update, ``DualCOIN.observe`` /
``observe_loss`` / ``step``, the exploration module's ``step``) is wrapped with
``time.process_time_ns`` (CPU time of this process: other jobs and the VM's steal do not
count). Reported per env step over the whole run (learning starts at step 1,000), with
``rest`` the run's CPU time not inside a wrapped call (the collector, the env, the
bookkeeping of the loop). The wrapper costs the same on both sides. Also reported: the sum
of COIN's own calls (``observe``, ``observe_loss``, ``step``, and the buffer's ``extend`` and
``sample``, where the offset runs) and the ratio by those calls alone, epsilon-greedy's
total over that total plus them.

With ``--update-alone N``: afterwards, the update step of each side's last run timed on
its own, outside the loop, on 50 batches sampled from each side's buffer (N updates per
measurement, the four combinations interleaved, 3 rounds): whether a difference of the
update inside the loop is the update's own.

With ``--lockstep``: each repeat runs the sides at once in one process, taking turns of
``--turn-steps`` env steps (``coinbench/lockstep.py``), each call timed by its thread's CPU
clock: the sides meet the same machine at every moment, which a machine whose speed drifts
between runs otherwise hides under its drift.

With ``--floor``: a third side, epsilon-greedy whose buffer has a transform that does
nothing (behind the recipe's ``ObservingCompose``, where the offset sits), and what its
``extend`` and ``sample`` cost over plain epsilon-greedy's: TorchRL's own cost of a buffer
transform in the loop, which any offset transform there pays.

Usage::

    python benchmarks/loop_pieces.py --steps 4000 --repeats 3 --json out.json
    python benchmarks/loop_pieces.py --steps 6000 --repeats 3 --floor --json out.json
    python benchmarks/loop_pieces.py --steps 4000 --repeats 3 --update-alone 400 --json out.json
    python benchmarks/loop_pieces.py --steps 6000 --repeats 3 --floor --lockstep --json out.json
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
import time
import warnings
from typing import Any

import torch

from coinbench.lockstep import add_lockstep_options
from coinbench.provenance import code_commit, machine_line, package_root, write_json

warnings.filterwarnings("ignore", message="No target network updater")

SIDES = ("dual-coin-egreedy", "egreedy")
#: with ``--floor``: epsilon-greedy whose replay buffer has a transform that does nothing,
#: behind the recipe's ``ObservingCompose`` (as COIN's offset is): TorchRL's own cost of a
#: buffer transform inside the loop, the least any offset transform there costs
FLOOR = "egreedy-noop-transform"
#: the pieces that are COIN's own calls (the buffer's two calls run the offset's paths)
COIN_CALLS = ("coin.observe", "coin.observe_loss", "coin.step", "extend", "sample")


def _timed(totals: dict[str, int], name: str, fn, clock=time.process_time_ns):
    def wrapper(*args, **kwargs):
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            totals[name] += clock() - t0

    return wrapper


def _instrument(p, config, floor: bool, totals, keep=None, clock=time.process_time_ns) -> None:
    """Wraps the calls of pipeline ``p`` (built for ``config``) that the loop makes per
    step with ``clock`` (``floor``: the replay buffer replaced by
    :func:`_noop_transform_buffer`'s first); ``keep`` receives the update step and the
    replay buffer, unwrapped."""
    if floor:
        p.rb = _noop_transform_buffer(config)
    if keep is not None:
        keep.update(update=p.update, rb=p.rb)
    p.update = _timed(totals, "update", p.update, clock)
    p.rb.extend = _timed(totals, "extend", p.rb.extend, clock)
    p.rb.sample = _timed(totals, "sample", p.rb.sample, clock)
    if keep is not None:
        keep["sample"] = type(p.rb).sample.__get__(p.rb)  # the buffer's own, unwrapped
    if p.coin is not None:
        for name in ("observe", "observe_loss", "step"):
            setattr(p.coin, name, _timed(totals, f"coin.{name}", getattr(p.coin, name), clock))
    if p.explore is not None:
        p.explore.step = _timed(totals, "explore.step", p.explore.step, clock)


def _per_step(totals: dict[str, int], total_ns: float, steps: int) -> dict[str, float]:
    """Microseconds per env step of each wrapped call, the rest and the total."""
    out = {k: v / 1e3 / steps for k, v in totals.items()}
    out["rest"] = (total_ns - sum(totals.values())) / 1e3 / steps
    out["total"] = total_ns / 1e3 / steps
    return out


def _noop_transform_buffer(config):
    """The recipe's replay buffer for ``config`` with one transform that does nothing, behind
    the ``ObservingCompose`` the recipe puts a ``RewardOffset`` in (on the fast path the
    recipe's buffer class, where the package has one: ``DirectSampleReplayBuffer``)."""
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.envs import Transform

    from torchrl_coin.training import _fast
    from torchrl_coin.training._fast import LeafwiseTensorStorage, ObservingCompose

    class NoOp(Transform):
        def forward(self, tensordict):
            return tensordict

        def _inv_call(self, tensordict):
            return tensordict

    storage_cls = LeafwiseTensorStorage if config.fast else LazyTensorStorage
    fast_cls = getattr(_fast, "DirectSampleReplayBuffer", ReplayBuffer)
    return (fast_cls if config.fast else ReplayBuffer)(
        storage=storage_cls(config.buffer_size),
        batch_size=None if config.fast else config.batch_size,
        transform=ObservingCompose(NoOp()),
    )


def run_side(
    strategy: str,
    env_id: str,
    steps: int,
    seed: int,
    keep: dict[str, Any] | None = None,
    frames_per_batch: int = 1,
) -> dict[str, float]:
    """CPU microseconds per env step of each wrapped call of one run (and ``total``);
    ``keep`` receives the run's update step and replay buffer (unwrapped). ``strategy``
    :data:`FLOOR` is epsilon-greedy with a buffer transform that does nothing."""
    import torchrl_coin.training.dqn as dqn
    from torchrl_coin.training import DQNConfig

    totals: dict[str, int] = collections.defaultdict(int)
    build = dqn.build_pipeline
    floor = strategy == FLOOR
    if floor:
        strategy = "egreedy"

    def instrumented(config):
        p = build(config)
        _instrument(p, config, floor, totals, keep)
        return p

    dqn.build_pipeline = instrumented
    try:
        t0 = time.process_time_ns()
        config = DQNConfig(
            env_id=env_id,
            strategy=strategy,
            total_steps=steps,
            seed=seed,
            frames_per_batch=frames_per_batch,
        )
        dqn.train_dqn(config)
        total = time.process_time_ns() - t0
    finally:
        dqn.build_pipeline = build
    return _per_step(totals, total, steps)


def run_lockstep(
    sides: tuple[str, ...],
    env_id: str,
    steps: int,
    seed: int,
    turn_steps: int,
    frames_per_batch: int = 1,
) -> dict[str, dict[str, float]]:
    """:func:`run_side` of every side at once, in lockstep (:mod:`coinbench.lockstep`):
    each call timed by its thread's CPU clock, each side's total its thread's CPU time."""
    import torchrl_coin.training.dqn as dqn
    from coinbench.lockstep import lockstep
    from torchrl_coin.training import DQNConfig

    configs = {
        side: DQNConfig(
            env_id=env_id,
            strategy="egreedy" if side == FLOOR else side,
            total_steps=steps,
            seed=seed,
            frames_per_batch=frames_per_batch,
        )
        for side in sides
    }
    side_of = {id(config): side for side, config in configs.items()}
    totals: dict[str, dict[str, int]] = {s: collections.defaultdict(int) for s in sides}
    build = dqn.build_pipeline

    def instrumented(config):
        p = build(config)
        side = side_of[id(config)]
        _instrument(p, config, side == FLOOR, totals[side], clock=time.thread_time_ns)
        return p

    dqn.build_pipeline = instrumented
    try:
        out = lockstep(configs, turn_steps=turn_steps, from_step=0)
    finally:
        dqn.build_pipeline = build
    return {s: _per_step(totals[s], out[s]["cpu_s"] * 1e9, steps) for s in sides}


def update_alone(kept: dict[str, dict[str, Any]], iters: int) -> dict[str, list[float]]:
    """CPU microseconds per update of each side's update step on each side's batches."""
    from torchrl_coin.training.denormals import flush_denormals

    batches = {s: [k["sample"](32) for _ in range(50)] for s, k in kept.items()}
    out: dict[str, list[float]] = collections.defaultdict(list)
    with flush_denormals():  # as inside train_dqn's fast path
        for _ in range(3):
            for side, k in kept.items():
                for source in kept:
                    t0 = time.process_time_ns()
                    for i in range(iters):
                        k["update"](batches[source][i % 50].clone())
                    per = (time.process_time_ns() - t0) / 1e3 / iters
                    out[f"update of {side} on batches of {source}"].append(per)
    return dict(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/loop_pieces.py")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames-per-batch", type=int, default=1)
    parser.add_argument(
        "--update-alone", type=int, default=0, metavar="N", help="see the module docstring"
    )
    parser.add_argument(
        "--floor", action="store_true", help=f"also run {FLOOR} (see FLOOR in the source)"
    )
    add_lockstep_options(parser, "each repeat runs the sides")
    parser.add_argument("--json", default=None, help="write the result here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    sides = (*SIDES, FLOOR) if args.floor else SIDES
    runs: dict[str, list[dict[str, float]]] = {s: [] for s in sides}
    kept: dict[str, dict[str, Any]] = {s: {} for s in sides}
    for rep in range(args.repeats):
        order = sides if rep % 2 == 0 else sides[::-1]
        if args.lockstep:  # the first turn alternates between the ends of the order
            done = run_lockstep(
                order, args.env, args.steps, args.seed, args.turn_steps, args.frames_per_batch
            )
        else:
            done = {
                s: run_side(s, args.env, args.steps, args.seed, kept[s], args.frames_per_batch)
                for s in order
            }
        for strategy in order:
            r = done[strategy]
            runs[strategy].append(r)
            print(
                f"rep {rep} {strategy}: " + " ".join(f"{k}={v:.1f}" for k, v in sorted(r.items())),
                flush=True,
            )
    keys = sorted({k for rs in runs.values() for r in rs for k in r})
    median = {
        s: {k: statistics.median(r.get(k, 0.0) for r in rs) for k in keys} for s, rs in runs.items()
    }
    coin, egreedy = median[SIDES[0]], median[SIDES[1]]
    extra = {k: coin[k] - egreedy[k] for k in keys}
    print("CPU us per env step, medians: piece, COIN, epsilon-greedy, difference")
    for k in keys:
        print(f"  {k:18s} {coin[k]:8.1f} {egreedy[k]:8.1f} {extra[k]:+8.1f}")
    print(f"ratio of steps per CPU second (total): {egreedy['total'] / coin['total']:.3f}")
    # the work COIN adds directly: its calls, without the update and the rest of the loop,
    # which run the same code on both sides (on different data)
    coin_calls = sum(extra.get(k, 0.0) for k in COIN_CALLS)
    by_calls = egreedy["total"] / (egreedy["total"] + coin_calls)
    print(f"COIN's calls: {coin_calls:+.1f} us per env step; ratio by those calls: {by_calls:.3f}")
    floor = None
    if args.floor:  # the buffer's two calls with a transform that does nothing
        noop = median[FLOOR]
        floor = sum(noop.get(k, 0.0) - egreedy.get(k, 0.0) for k in ("extend", "sample"))
        print(
            f"{FLOOR}: extend+sample {floor:+.1f} us per env step over epsilon-greedy; "
            f"ratio by that alone: {egreedy['total'] / (egreedy['total'] + floor):.3f}"
        )
    kept = {s: k for s, k in kept.items() if s in SIDES}
    if args.update_alone > 0 and args.lockstep:
        raise SystemExit("loop_pieces: --update-alone runs after the sequential runs only")
    alone = update_alone(kept, args.update_alone) if args.update_alone > 0 else {}
    for name, values in alone.items():
        print(f"{name}: " + " ".join(f"{v:.1f}" for v in values) + " us per update")
    out = {
        "env": args.env,
        "steps": args.steps,
        "frames_per_batch": args.frames_per_batch,
        "repeats": args.repeats,
        "lockstep": args.lockstep,
        "turn_steps": args.turn_steps if args.lockstep else None,
        "clock": "thread CPU time, sides in lockstep" if args.lockstep else "process CPU time",
        "code": code_commit("torchrl_coin", root=package_root()),
        "package": str(package_root()),
        "machine": machine_line(),
        "median_us_per_step": median,
        "coin_minus_egreedy_us_per_step": extra,
        "ratio_steps_per_cpu_s": egreedy["total"] / coin["total"],
        "coin_calls_us_per_step": coin_calls,
        "ratio_by_coin_calls": by_calls,
        "noop_transform_us_per_step": floor,
        "runs": runs,
        "update_alone_us": alone,
    }
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
