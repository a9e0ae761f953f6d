"""What the replay buffer's transform path costs per call: no transform, a transform that does
nothing, and the recommended ``RewardOffset``.

Three buffers built as the recipe's fast path builds them (``LeafwiseTensorStorage``, the
recipe's ``DirectSampleReplayBuffer`` where the package has it, else ``ReplayBuffer``, the
transform in an ``ObservingCompose``), each fed the same batches of
``--frames`` frames (one by default) with CartPole-v1's shapes (reward 1 per step, an
ending every 50th frame). After 1,000 frames written, each round makes ``--calls`` writes
(``rb.extend``) and then draws ``--calls`` batches of 32 (``rb.sample(32)``), the three buffers in turn
(the order rotating per round); CPU microseconds per call (``time.process_time_ns``),
medians over the rounds. Outside the DQN loop, so the caches hold only the buffer's data:
the same calls cost more inside the loop (``benchmarks/loop_pieces.py``).

The difference between the first two buffers is TorchRL's transform path itself
(``Compose``, the unlock of the sampled batch and the dispatch context around the
transform, where ``ReplayBuffer.sample`` runs them); between the last two it is
``RewardOffset``'s own work: the statistics of the capped terminal value gathered on the
write (the median sample fills over the first
10,000 non-terminal rewards, so with the default ``--rounds`` and ``--calls``, and with
``--frames 10 --calls 100``, every write adds to it) and the shift on the sample.

Usage::

    python benchmarks/buffer_path.py --rounds 5 --calls 1000 --json out.json
    python benchmarks/buffer_path.py --rounds 5 --calls 100 --frames 10 --json out.json
    python benchmarks/buffer_path.py --rounds 5 --calls 100 --frames 10 --plain --json out.json

With ``--plain`` the buffers are built as the README's quick start builds one: TorchRL's
``ReplayBuffer`` over a ``LazyTensorStorage``, the transform passed as it is (TorchRL's
``Compose`` around it, its inverse's shallow copy and module calls included).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Transform

from coinbench.provenance import code_commit, machine_line, write_json
from torchrl_coin import RewardOffset
from torchrl_coin.training import _fast
from torchrl_coin.training._fast import LeafwiseTensorStorage, ObservingCompose

SIDES = ("no transform", "no-op transform", "RewardOffset()")


class NoOpTransform(Transform):
    """A buffer transform whose write and sample paths return the data as they get it."""

    def forward(self, tensordict):
        return tensordict

    def _inv_call(self, tensordict):
        return tensordict


def frame(i: int, size: int = 1) -> TensorDict:
    """``size`` collected frames (frames ``i * size`` on) with CartPole-v1's shapes and the
    keys the recipe stores."""
    steps = torch.arange(i * size, (i + 1) * size).reshape(size, 1)
    ended = steps % 50 == 49
    nxt = TensorDict(
        {
            "observation": torch.randn(size, 4),
            "reward": torch.ones(size, 1),
            "terminated": ended,
            "done": ended.clone(),
        },
        batch_size=[size],
    )
    action = torch.nn.functional.one_hot(steps.reshape(-1) % 2, 2)
    return TensorDict(
        {"observation": torch.randn(size, 4), "action": action, "next": nxt}, batch_size=[size]
    )


def make_buffer(side: str, size: int, plain: bool = False) -> ReplayBuffer:
    """The buffer of ``side`` as the recipe's fast path builds it, or with ``plain`` as
    the README's quick start does (a ``LazyTensorStorage``, the transform passed as it
    is: TorchRL wraps it in its ``Compose``)."""
    transform = {
        "no transform": None,
        "no-op transform": NoOpTransform,
        "RewardOffset()": lambda: RewardOffset(0.1, gamma=0.99),
    }[side]
    if plain:
        made = None if transform is None else transform()
        return ReplayBuffer(storage=LazyTensorStorage(size), transform=made)
    return getattr(_fast, "DirectSampleReplayBuffer", ReplayBuffer)(
        storage=LeafwiseTensorStorage(size),
        transform=None if transform is None else ObservingCompose(transform()),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/buffer_path.py")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--calls", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=1, help="frames per write")
    parser.add_argument(
        "--plain",
        action="store_true",
        help="TorchRL's buffer as the README's quick start builds it, not the recipe's",
    )
    parser.add_argument("--json", default=None, help="write the result here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    if args.frames < 1:
        parser.error(f"--frames must be at least 1, got {args.frames}")
    frames = [frame(i, args.frames) for i in range(100)]
    buffers = {side: make_buffer(side, 100_000, args.plain) for side in SIDES}
    for rb in buffers.values():
        for i in range(max(1000 // args.frames, 1)):
            rb.extend(frames[i % len(frames)])
    per_call: dict[str, dict[str, list[float]]] = {s: {"extend": [], "sample": []} for s in SIDES}
    for r in range(args.rounds):
        order = SIDES[r % len(SIDES) :] + SIDES[: r % len(SIDES)]
        for side in order:
            rb = buffers[side]
            t0 = time.process_time_ns()
            for i in range(args.calls):
                rb.extend(frames[i % len(frames)])
            t1 = time.process_time_ns()
            for _ in range(args.calls):
                rb.sample(32)
            t2 = time.process_time_ns()
            per_call[side]["extend"].append((t1 - t0) / args.calls / 1e3)
            per_call[side]["sample"].append((t2 - t1) / args.calls / 1e3)
        print(
            f"round {r}: "
            + "; ".join(
                f"{s}: extend {per_call[s]['extend'][-1]:.1f} sample {per_call[s]['sample'][-1]:.1f}"
                for s in SIDES
            ),
            flush=True,
        )
    median = {s: {k: statistics.median(v) for k, v in d.items()} for s, d in per_call.items()}
    print(f"CPU us per call, medians: buffer, extend ({args.frames} frames), sample(32)")
    for s in SIDES:
        print(f"  {s:16s} {median[s]['extend']:7.1f} {median[s]['sample']:7.1f}")
    out = {
        "rounds": args.rounds,
        "calls": args.calls,
        "frames_per_write": args.frames,
        "buffer": "plain TorchRL (LazyTensorStorage)" if args.plain else "the recipe's",
        "machine": machine_line(),
        "code": code_commit("torchrl_coin", "benchmarks/buffer_path.py"),
        "median_us_per_call": median,
        "us_per_call": per_call,
    }
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
