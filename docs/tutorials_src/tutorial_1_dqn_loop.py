"""
Add COIN to your DQN pipeline
=============================

A TorchRL DQN loop written by hand, on CartPole-v1, with dual-COIN exploration.
COIN needs two objects: a :class:`~torchrl_coin.RewardOffset` in the replay
buffer and a :class:`~torchrl_coin.DualCOIN` controller that watches the
collected batches and raises the offset at COIN iterations.
"""

# %%
# The usual TorchRL parts
# -----------------------
# An env with ``StepCounter`` and ``RewardSum`` (COIN reads the finished
# episodes' returns that ``RewardSum`` writes), a greedy ``QValueActor``, a
# collector. No epsilon: COIN explores by making values optimistic.
import matplotlib.pyplot as plt
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin import DispersionTrigger, DualCOIN, RewardOffset

torch.manual_seed(0)
env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))
env.set_seed(0)
qnet = QValueActor(
    MLP(out_features=2, num_cells=[64, 64]), in_keys=["observation"], spec=env.action_spec
)
qnet(env.reset())
gamma = 0.99

# %%
# The COIN parts
# --------------
# The offset lives in the replay buffer: raw rewards are stored, ``r - B`` is
# what the loss samples. ``terminal_correction=True`` makes a terminal
# transition pay the value of an absorbing state, so that falling does not
# become attractive when ``B`` grows. For this short demo the dispersion
# threshold is loose (0.3) so that COIN iterations happen within a few thousand
# steps; the default is 0.05.
offset = RewardOffset(terminal_correction=True, gamma=gamma)
buffer = ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=32, transform=offset)
coin = DualCOIN(
    offset,
    qnet,
    buffer,
    gamma=gamma,
    horizon=500,
    trigger=DispersionTrigger(threshold=0.3, window=10, min_episodes_between=10),
)
print(coin)

# %%
# The loop
# --------
loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
loss.make_value_estimator(gamma=gamma)
target_update = SoftUpdate(loss, tau=0.005)
optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
collector = Collector(
    env, qnet, frames_per_batch=10, total_frames=3000, auto_register_policy_transforms=False
)

returns, offsets, steps = [], [], 0
for batch in collector:
    coin.observe(batch)
    buffer.extend(batch)
    steps += batch.numel()
    done = batch["next", "done"].squeeze(-1)
    for r in batch["next", "episode_reward"][done].tolist():
        returns.append(r)
        offsets.append(coin.offset)
    if steps >= 500:
        for _ in range(batch.numel()):
            sample = buffer.sample()
            value = loss(sample)["loss"]
            optim.zero_grad()
            value.backward()
            optim.step()
            target_update.step()
    coin.step()
collector.shutdown()
print(f"{len(returns)} episodes, COIN iterations: {coin.iterations}, offset: {coin.offset:.3f}")
print(coin.metrics())

# %%
# What happened
# -------------
# Each step up of the offset is a COIN iteration.
fig, ax = plt.subplots(figsize=(6, 3.5))
ax.plot(returns, label="episode return")
ax2 = ax.twinx()
ax2.step(range(len(offsets)), offsets, color="C1", label="offset B")
ax.set_xlabel("episode")
ax.set_ylabel("return")
ax2.set_ylabel("offset B")
fig.legend(loc="upper left")
fig.tight_layout()
