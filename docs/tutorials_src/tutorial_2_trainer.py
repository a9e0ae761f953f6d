"""
COIN in TorchRL's DQN recipe
============================

TorchRL's own DQN recipe, :class:`~torchrl.trainers.algorithms.DQNTrainer`, with
dual-COIN added in about ten lines, checkpointing included.
:class:`~torchrl_coin.DualCOIN` is a TorchRL trainer hook:
``coin.register(trainer)`` observes the collected batches (``batch_process``),
performs COIN iterations after the optimisation steps (``post_steps``), logs its
state (``pre_steps_log``) and registers itself as a trainer module, so the
trainer's checkpoint carries COIN's state next to the networks and the replay
buffer.
"""

# %%
# TorchRL's recipe
# ----------------
# A function that builds the usual DQN parts and the trainer. The lines marked
# ``# COIN`` are all that COIN adds: the offset as the replay buffer's transform,
# the controller, and ``register``. The collector runs the greedy ``qnet``
# (no epsilon-greedy module): COIN does the exploring.
import tempfile
from pathlib import Path

import torch
from torchrl.checkpoint import Checkpoint
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate
from torchrl.trainers.algorithms.dqn import DQNTrainer

from torchrl_coin import DualCOIN, RewardOffset  # COIN

FRAMES = 2_000
checkpoint_file = Path(tempfile.mkdtemp()) / "dqn_coin"


def make_trainer(seed: int = 0):
    torch.manual_seed(seed)
    env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))
    env.set_seed(seed)
    qnet = QValueActor(
        MLP(out_features=2, num_cells=[64, 64]), in_keys=["observation"], spec=env.action_spec
    )
    qnet(env.reset())
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=0.99)  # COIN
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(50_000),
        batch_size=32,
        transform=offset,  # COIN: transform
    )
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    collector = Collector(
        env,
        qnet,
        frames_per_batch=10,
        total_frames=FRAMES,
        init_random_frames=500,
        auto_register_policy_transforms=False,
    )
    trainer = DQNTrainer(
        collector=collector,
        total_frames=FRAMES,
        frame_skip=1,
        optim_steps_per_batch=10,  # one gradient step per env step
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=1e-3),
        replay_buffer=buffer,
        target_net_updater=SoftUpdate(loss, tau=0.005),
        progress_bar=False,
        episode_reward_key="episode_reward",  # what RewardSum writes
        checkpoint=Checkpoint(),
        save_trainer_file=checkpoint_file,  # saved every 10,000 frames and at the end
    )
    coin = DualCOIN(offset, qnet, buffer, gamma=0.99, loss_module=loss)  # COIN
    coin.register(trainer)  # COIN: hooks + checkpoint
    return trainer, coin


# %%
# Train
# -----
# ``trainer.train()`` runs the recipe; COIN's hooks run inside it, and its
# metrics reach the trainer's log (and its logger, if one is given).
trainer, coin = make_trainer()
trainer.train()
print(coin)
print({k: round(v, 3) for k, v in coin.metrics().items() if v == v})  # finite values

# %%
# Resume from the checkpoint
# --------------------------
# The trainer saved itself at the end of training, COIN included (under
# ``trainer_module.dual_coin``). A fresh trainer loads it: the offset, the
# trigger's state (its probe set, its counters and the scale it has seen) and
# the episode count come back with the networks and the buffer.
fresh_trainer, fresh_coin = make_trainer()
print(f"before loading: {fresh_coin.episodes} episodes, offset {fresh_coin.offset:.3f}")
fresh_trainer.load_from_file(checkpoint_file)
print(f"after loading:  {fresh_coin.episodes} episodes, offset {fresh_coin.offset:.3f}")
print({k: round(v, 3) for k, v in fresh_coin.metrics().items() if v == v})
assert fresh_coin.offset == coin.offset and fresh_coin.episodes == coin.episodes
