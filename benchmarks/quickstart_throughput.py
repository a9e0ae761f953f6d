"""Throughput of the README's quick-start loop: COIN against epsilon-greedy, in lockstep.

The loop is the one the README's quick start writes by hand with TorchRL's parts (a
``Collector`` of 10 frames per batch, a ``ReplayBuffer`` over a ``LazyTensorStorage``,
``DQNLoss``, ``SoftUpdate``, Adam, one gradient step per env step, epsilon-greedy acting
annealed over the first fifth of the frames), run twice: with COIN (the buffer's
``RewardOffset()`` and ``DualCOIN.from_loss``, the recommended configuration, and its
three calls) and without (the same loop, no transform, no controller: epsilon-greedy).
Both run at once in one process, taking turns of ``--turn-steps`` env steps, each timed by
its own thread's CPU clock (:func:`coinbench.lockstep.lockstep_loops`), so that a machine
whose speed drifts slows both alike. Reported per repeat: CPU microseconds per env step
after ``--from-step`` and the ratio of steps per CPU second, COIN over epsilon-greedy.
``--check`` runs epsilon-greedy on both sides: how far from 1 the instrument comes out.

The two loops learn differently (with COIN the agent's episodes are shorter early on, and
an env reset costs more than a step), so the whole-loop ratio holds more than COIN's own
cost. Each side's buffer and controller calls are therefore also timed, by the same
thread clock, over the whole run: COIN's calls are the controller's three plus what its
buffer's ``extend`` and ``sample`` cost over epsilon-greedy's, and the ratio by those calls
is epsilon-greedy's total over that total plus them.

Usage::

    python benchmarks/quickstart_throughput.py --frames 20000 --repeats 3 --json out.json
    python benchmarks/quickstart_throughput.py --frames 20000 --repeats 3 --check --json out.json
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from collections.abc import Callable

import torch

from coinbench.lockstep import lockstep_loops
from coinbench.provenance import code_commit, machine_line, package_root, write_json

warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")


def quickstart_loop(
    coin: bool,
    total_frames: int,
    seed: int = 0,
    tick: Callable[[int], None] | None = None,
    totals: dict[str, int] | None = None,
) -> dict:
    """The README's quick-start loop for ``total_frames`` env steps, with COIN or without
    (epsilon-greedy alone); ``tick(n)`` is called after each collected batch of ``n``
    frames and its updates; ``totals`` (where given) adds up the thread CPU nanoseconds of
    the buffer's and the controller's calls by name. Returns the episodes, COIN iterations
    and offset."""
    from tensordict.nn import TensorDictSequential
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
    from torchrl.modules import MLP, EGreedyModule, QValueActor
    from torchrl.objectives import DQNLoss, SoftUpdate

    from torchrl_coin import DualCOIN, RewardOffset

    torch.manual_seed(seed)
    env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))
    env.set_seed(seed)
    qnet = QValueActor(
        MLP(out_features=2, num_cells=[64, 64]), in_keys=["observation"], spec=env.action_spec
    )
    qnet(env.reset())
    offset = RewardOffset() if coin else None
    buffer = ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=32, transform=offset)
    loss_module = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss_module.make_value_estimator(gamma=0.99)
    controller = DualCOIN.from_loss(loss_module, buffer) if coin else None
    if totals is not None:
        _time_calls(buffer, ("extend", "sample"), "buffer.", totals)
        if controller is not None:
            _time_calls(controller, ("observe", "observe_loss", "step"), "coin.", totals)
    target_update = SoftUpdate(loss_module, tau=0.005)
    optim = torch.optim.Adam(loss_module.parameters(), lr=1e-3)
    explore = EGreedyModule(env.action_spec, eps_end=0.05, annealing_num_steps=total_frames // 5)
    collector = Collector(
        env,
        TensorDictSequential(qnet, explore),
        frames_per_batch=10,
        total_frames=total_frames,
        init_random_frames=500,
        auto_register_policy_transforms=False,
    )
    returns: list[float] = []
    for batch in collector:
        if controller is not None:
            controller.observe(batch)
        explore.step(batch.numel())
        buffer.extend(batch)
        returns += batch["next", "episode_reward"][batch["next", "done"]].tolist()
        if len(buffer) >= 500:
            for _ in range(batch.numel()):
                sample = buffer.sample()
                loss = loss_module(sample)["loss"]
                optim.zero_grad()
                loss.backward()
                optim.step()
                target_update.step()
                if controller is not None:
                    controller.observe_loss(sample)
            if controller is not None:
                controller.step()
        if tick is not None:
            tick(batch.numel())
    collector.shutdown()
    return {
        "episodes": len(returns),
        "iterations": 0 if controller is None else controller.iterations,
        "offset": 0.0 if controller is None else controller.offset,
        "offset_started": controller is not None
        and (controller.start is None or controller.start.ready),
    }


def _time_calls(obj: object, names: tuple[str, ...], prefix: str, totals: dict[str, int]) -> None:
    """Replaces the methods ``names`` of ``obj`` by wrappers that add their calls' thread
    CPU nanoseconds to ``totals[prefix + name]``."""
    for name in names:
        call = getattr(obj, name)

        def timed(*args, _call=call, _key=prefix + name, **kwargs):
            t0 = time.thread_time_ns()
            try:
                return _call(*args, **kwargs)
            finally:
                totals[_key] = totals.get(_key, 0) + time.thread_time_ns() - t0

        setattr(obj, name, timed)


def coin_calls(sides: dict[str, dict], coin: str = "coin", plain: str = "egreedy") -> dict:
    """COIN's calls per env step of one repeat (CPU microseconds): the controller's and
    what its buffer's calls cost over the epsilon-greedy side's, and the ratio by them."""
    a, b = sides[coin]["calls_us_per_step"], sides[plain]["calls_us_per_step"]
    own = sum(v for k, v in a.items() if k.startswith("coin."))
    buffer = sum(a.get(k, 0.0) - b.get(k, 0.0) for k in ("buffer.extend", "buffer.sample"))
    total = sides[plain]["us_per_run_step"]
    return {
        "controller": own,
        "buffer_over_egreedy": buffer,
        "total": own + buffer,
        "ratio_by_coin_calls": total / (total + own + buffer),
    }


def bench(args: argparse.Namespace) -> dict:
    sides = ("egreedy", "egreedy, again") if args.check else ("coin", "egreedy")
    repeats = []
    for r in range(args.repeats):
        order = sides if r % 2 == 0 else sides[::-1]
        totals: dict[str, dict[str, int]] = {name: {} for name in order}
        loops = {
            name: (
                lambda tick, coin=(name == "coin"), t=totals[name]: quickstart_loop(
                    coin, args.frames, args.seed, tick, t
                )
            )
            for name in order
        }
        out = lockstep_loops(loops, turn_steps=args.turn_steps, from_step=args.from_step)
        for name in order:
            side = out[name]
            side["us_per_run_step"] = side["cpu_s"] / side["steps"] * 1e6
            side["calls_us_per_step"] = {
                k: v / side["steps"] / 1e3 for k, v in sorted(totals[name].items())
            }
        ratio = out[sides[1]]["us_per_step_after"] / out[sides[0]]["us_per_step_after"]
        rep = {"order": list(order), "sides": out, "ratio": ratio}
        line = f"rep {r}: " + ", ".join(
            f"{s} {out[s]['us_per_step_after']:.1f} us/step ({out[s]['episodes']} episodes)"
            for s in sides
        )
        if not args.check:
            rep["coin_calls"] = coin_calls(out)
            calls = rep["coin_calls"]
            line += f"; COIN's calls {calls['total']:+.1f} us/step, ratio by them {calls['ratio_by_coin_calls']:.3f}"
        repeats.append(rep)
        print(f"{line}; ratio {ratio:.3f}", flush=True)
    ratios = [rep["ratio"] for rep in repeats]
    print(
        f"quick-start loop, steps per CPU second, {sides[0]} over {sides[1]} in lockstep: "
        f"per repeat {', '.join(f'{x:.3f}' for x in ratios)}, median {statistics.median(ratios):.3f}"
    )
    by_calls = [rep["coin_calls"]["ratio_by_coin_calls"] for rep in repeats if "coin_calls" in rep]
    if by_calls:
        print(
            f"ratio by COIN's calls: per repeat {', '.join(f'{x:.3f}' for x in by_calls)}, "
            f"median {statistics.median(by_calls):.3f}"
        )
    return {
        "ratios_by_coin_calls": by_calls,
        "frames": args.frames,
        "from_step": args.from_step,
        "turn_steps": args.turn_steps,
        "seed": args.seed,
        "check": args.check,
        "sides": list(sides),
        "ratios": ratios,
        "median_ratio": statistics.median(ratios),
        "repeats": repeats,
        "machine": machine_line(),
        "code": code_commit("torchrl_coin", "benchmarks/quickstart_throughput.py"),
        "package": package_commit(),
    }


def package_commit() -> dict:
    """The checkout the imported ``torchrl_coin`` comes from (it may be another than this
    script's: a worktree of another commit on ``PYTHONPATH``), as :func:`code_commit`."""
    root = package_root()
    return {"path": str(root), **code_commit("torchrl_coin", root=root)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/quickstart_throughput.py")
    parser.add_argument("--frames", type=int, default=20_000, help="env steps per loop")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--from-step", type=int, default=1_000, help="timed after this step")
    parser.add_argument("--turn-steps", type=int, default=100)
    parser.add_argument(
        "--check", action="store_true", help="epsilon-greedy on both sides (the instrument)"
    )
    parser.add_argument("--json", default=None, help="write the result here")
    args = parser.parse_args(argv)
    if args.frames <= args.from_step:
        parser.error(f"--frames ({args.frames}) must exceed --from-step ({args.from_step})")
    torch.set_num_threads(1)
    out = bench(args)
    print(out["machine"])
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
