"""Dual-COIN on TorchRL's ``DQNTrainer``: one ``register`` call.

    python examples/dqn_trainer_coin.py                       # 5,000 env steps, 2 to 3 minutes
    python examples/dqn_trainer_coin.py --total-steps 20000   # 10 to 15 minutes

(times on two CPU cores: one gradient step per env step, on a 256x256 MLP.)

``DualCOIN.register(trainer)`` hooks the controller into the trainer
(``batch_process``: observe collected batches; ``post_steps``: maybe a COIN
iteration; ``pre_steps_log``: log the offset and the dispersion) and registers
it as a module, so the trainer's checkpoints carry COIN's state.
"""

from __future__ import annotations

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate
from torchrl.trainers.algorithms.dqn import DQNTrainer

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import make_bonus_rule


def build(total_steps: int, seed: int = 0, progress: bool = True, **coin_kwargs):
    """Builds the trainer and the COIN controller registered on it (``coin_kwargs`` go to DualCOIN)."""
    torch.manual_seed(seed)
    env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))
    env.set_seed(seed)
    qnet = QValueActor(
        MLP(out_features=2, num_cells=[256, 256]), in_keys=["observation"], spec=env.action_spec
    )
    qnet(env.reset())
    gamma = 0.99
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=gamma)
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000), batch_size=32, transform=offset)
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=gamma)
    collector = Collector(
        env,
        qnet,  # greedy: COIN explores through the offset
        frames_per_batch=10,
        total_frames=total_steps,
        init_random_frames=500,
        auto_register_policy_transforms=False,
    )
    trainer = DQNTrainer(
        collector=collector,
        total_frames=total_steps,
        frame_skip=1,
        optim_steps_per_batch=10,  # one gradient step per env step
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=1e-3),
        replay_buffer=buffer,
        target_net_updater=SoftUpdate(loss, tau=0.005),
        progress_bar=progress,
        log_interval=1000,
        save_trainer_interval=10**9,
        episode_reward_key="episode_reward",  # what RewardSum writes
    )
    if coin_kwargs.get("bonus_rule") == "paper":  # b_dual with CartPole's horizon T = 500
        coin_kwargs["bonus_rule"] = make_bonus_rule("paper", gamma=gamma, horizon=500)
    coin = DualCOIN(offset, qnet, buffer, gamma=gamma, loss_module=loss, seed=seed, **coin_kwargs)
    coin.register(trainer)
    return trainer, coin


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--total-steps",
        type=int,
        default=5_000,
        help="env steps (default 5000: 2 to 3 minutes on two CPU cores)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    args = parser.parse_args(argv)
    trainer, coin = build(args.total_steps, args.seed)
    trainer.train()
    print(f"COIN iterations {coin.iterations}, offset {coin.offset:.3f}, episodes {coin.episodes}")


if __name__ == "__main__":
    main()
