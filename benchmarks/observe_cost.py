"""What the controller's per-frame calls cost: ``observe`` + ``observe_loss`` + ``step``.

The recommended configuration (``DualCOIN.from_loss(loss, rb)`` with ``RewardOffset()``
in the replay buffer) on one-frame batches, one gradient update per frame, as the
recommended training loop runs it: observe the batch, extend the buffer, sample, run the
loss, ``observe_loss(sample)``, ``step()``. Only the controller's three calls are timed
(CPU clock of this thread), frame by frame; the converged trigger's measurements (every
``check_every`` frames) are included. Reports the median and the mean microseconds per
frame over ``--frames`` timed frames after ``--warmup`` frames, for each of ``--repeats``
runs, and the medians of those.

Synthetic CartPole-like frames: 4-dim observations, 2 actions, reward 1 per step,
episodes of 10 to 40 steps; torch threads 1.

Usage::

    python benchmarks/observe_cost.py --frames 5000 --repeats 3 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
import warnings

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset

warnings.filterwarnings("ignore", category=UserWarning)


def machine() -> str:
    """The machine line of the results."""
    return (
        f"{os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}), no GPU, "
        f"shared with other jobs; torch {torch.__version__}, threads=1, "
        f"python {platform.python_version()}"
    )


def frames(n: int, seed: int) -> list[TensorDict]:
    """``n`` one-frame batches as a collector yields them (``[1]``-shaped)."""
    g = torch.Generator().manual_seed(seed)
    out = []
    length, step, ret = int(torch.randint(10, 40, (1,), generator=g)), 0, 0.0
    for _ in range(n):
        step += 1
        ret += 1.0
        done = step >= length
        out.append(
            TensorDict(
                {
                    "observation": torch.randn(1, 4, generator=g),
                    "action": torch.nn.functional.one_hot(torch.randint(2, (1,), generator=g), 2),
                    "next": {
                        "observation": torch.randn(1, 4, generator=g),
                        "reward": torch.ones(1, 1),
                        "done": torch.tensor([[done]]),
                        "terminated": torch.tensor([[done and step < 39]]),
                        "truncated": torch.tensor([[done and step >= 39]]),
                        "episode_reward": torch.tensor([[ret]]),
                    },
                },
                [1],
            )
        )
        if done:
            length, step, ret = int(torch.randint(10, 40, (1,), generator=g)), 0, 0.0
    return out


def run(num_frames: int, warmup: int, seed: int) -> list[float]:
    """Microseconds of ``observe`` + ``observe_loss`` + ``step`` for each timed frame."""
    torch.manual_seed(seed)
    qnet = QValueActor(
        MLP(in_features=4, out_features=2, num_cells=[64, 64]),
        in_keys=["observation"],
        spec=OneHot(2),
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    rb = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=32, transform=RewardOffset())
    coin = DualCOIN.from_loss(loss, rb)
    clock = time.thread_time_ns
    costs = []
    for i, batch in enumerate(frames(warmup + num_frames, seed)):
        t0 = clock()
        coin.observe(batch)
        spent = clock() - t0
        rb.extend(batch)
        if len(rb) >= 64:
            sample = rb.sample()
            loss(sample)
            t0 = clock()
            coin.observe_loss(sample)
            spent += clock() - t0
        t0 = clock()
        coin.step()
        spent += clock() - t0
        if i >= warmup:
            costs.append(spent / 1e3)
    coin.metrics()  # reads what was observed (and checks it)
    return costs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=5000, help="timed frames per repeat")
    parser.add_argument("--warmup", type=int, default=1000, help="untimed frames first")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="where to write the results")
    args = parser.parse_args()
    torch.set_num_threads(1)
    medians, means = [], []
    for r in range(args.repeats):
        costs = run(args.frames, args.warmup, args.seed + r)
        medians.append(statistics.median(costs))
        means.append(statistics.fmean(costs))
        print(f"repeat {r}: median {medians[-1]:.1f} us, mean {means[-1]:.1f} us per frame")
    out = {
        "machine": machine(),
        "frames": args.frames,
        "warmup": args.warmup,
        "median_us": statistics.median(medians),
        "mean_us": statistics.median(means),
        "medians_us": medians,
        "means_us": means,
    }
    print(
        f"observe + observe_loss + step: median {out['median_us']:.1f} us, "
        f"mean {out['mean_us']:.1f} us per frame ({out['machine']})"
    )
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
