"""
COIN with TorchRL's Trainer
===========================

``DualCOIN`` is a TorchRL trainer hook: ``coin.register(trainer)`` observes
collected batches (``batch_process``), performs COIN iterations after the
optimisation steps (``post_steps``), logs its state (``pre_steps_log``) and
registers itself as a module, so the trainer's checkpoints carry it.
"""

# %%
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate
from torchrl.trainers.algorithms.dqn import DQNTrainer

from torchrl_coin import DualCOIN, RewardOffset, ScheduleTrigger

torch.manual_seed(0)
env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))
qnet = QValueActor(
    MLP(out_features=2, num_cells=[64, 64]), in_keys=["observation"], spec=env.action_spec
)
qnet(env.reset())
offset = RewardOffset(terminal_correction=True, gamma=0.99)
buffer = ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=32, transform=offset)
loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
loss.make_value_estimator(gamma=0.99)

trainer = DQNTrainer(
    collector=Collector(
        env,
        qnet,
        frames_per_batch=10,
        total_frames=2000,
        init_random_frames=500,
        auto_register_policy_transforms=False,
    ),
    total_frames=2000,
    frame_skip=1,
    optim_steps_per_batch=10,
    loss_module=loss,
    optimizer=torch.optim.Adam(loss.parameters(), lr=1e-3),
    replay_buffer=buffer,
    target_net_updater=SoftUpdate(loss, tau=0.005),
    progress_bar=False,
    episode_reward_key="episode_reward",
    save_trainer_interval=10**9,
)

# %%
# One call adds COIN. A schedule trigger (every 10 episodes) makes the
# iterations visible in this short run.
coin = DualCOIN(offset, qnet, buffer, gamma=0.99, horizon=500, trigger=ScheduleTrigger(10))
coin.register(trainer)
trainer.train()
print(coin)
print("logged:", {k: v[-1] for k, v in trainer._log_dict.items() if k.startswith("coin/")})
