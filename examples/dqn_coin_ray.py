"""Dual-COIN with Ray-based distributed collection (TorchRL's ``RayCollector``).

    pip install -e ".[ray]"        # from a clone of the repository
    python examples/dqn_coin_ray.py               # 5,000 env steps, 3 to 5 minutes
    python examples/dqn_coin_ray.py --total-steps 20000 --workers 2   # 15 to 20 minutes
    python examples/dqn_coin_ray.py --verbose     # also the workers' own output

(times on two CPU cores, where the workers and the learner share the cores; Ray's start
takes about 20 s of them.)

Collector actors step copies of the env (on this machine or a Ray cluster); the
learner keeps the replay buffer, the ``RewardOffset`` and the ``DualCOIN``
controller. Nothing about COIN runs in the workers: they act greedily with the
latest weights, and the offset is applied at sample time on the learner, so COIN
behaves as with a single local collector.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import sys

import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

import torchrl_coin.training
from torchrl_coin import DualCOIN, RewardOffset

# the env factory travels to the Ray workers by reference, so it must be importable there:
# use a function from an installed package (here torchrl_coin's), not one of this script
make_env = functools.partial(torchrl_coin.training.make_env, "CartPole-v1")


def run(
    total_steps: int,
    workers: int = 2,
    frames_per_batch: int = 100,
    ray_init_config: dict | None = None,
    **coin_kwargs,
) -> DualCOIN:
    """Trains with ``workers`` Ray collector actors; returns the COIN controller."""
    from torchrl.collectors.distributed import RayCollector

    env = make_env()
    qnet = QValueActor(
        MLP(out_features=2, num_cells=[64, 64]), in_keys=["observation"], spec=env.action_spec
    )
    qnet(env.reset())
    gamma = 0.99
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=gamma)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=32, transform=offset)
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=gamma)
    coin = DualCOIN.from_loss(loss, buffer, **coin_kwargs)  # gamma from the loss
    target_update = SoftUpdate(loss, tau=0.005)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)

    collector = RayCollector(
        [make_env] * workers,
        qnet,
        frames_per_batch=frames_per_batch,
        total_frames=total_steps,
        sync=True,
        ray_init_config=ray_init_config,
        remote_configs={"num_cpus": 1 / workers, "num_gpus": 0, "memory": 512 * 1024**2},
    )
    try:
        for batch in collector:
            coin.observe(batch)  # episode returns from every worker
            buffer.extend(batch.reshape(-1))
            for _ in range(batch.numel()):  # one gradient step per env step
                sample = buffer.sample()
                value = loss(sample)["loss"]
                optim.zero_grad()
                value.backward()
                optim.step()
                target_update.step()
                coin.observe_loss(sample)  # updates and TD errors: the trigger's signals
            coin.step()
            collector.update_policy_weights_()  # workers act with the new greedy policy
    finally:
        collector.shutdown()
    return coin


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--total-steps",
        type=int,
        default=5_000,
        help="env steps (default 5000: 3 to 5 minutes on two CPU cores)",
    )
    parser.add_argument("--workers", type=int, default=2, help="Ray collector actors (default 2)")
    parser.add_argument(
        "--verbose", action="store_true", help="show the workers' output on this terminal"
    )
    args = parser.parse_args(argv)
    if importlib.util.find_spec("ray") is None:
        sys.exit(f'{parser.prog}: Ray is not installed; pip install "torchrl-coin[ray]"')
    ray_init_config = None
    if (
        not args.verbose
    ):  # the workers' output (Ray prefixes it with their reprs) stays in Ray's logs
        ray_init_config = {
            "address": None,
            "num_cpus": None,
            "num_gpus": None,
            "log_to_driver": False,
        }
    coin = run(args.total_steps, args.workers, ray_init_config=ray_init_config)
    print(f"episodes {coin.episodes}, COIN iterations {coin.iterations}, offset {coin.offset:.3f}")


if __name__ == "__main__":
    main()
