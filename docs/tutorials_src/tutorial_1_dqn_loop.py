"""
Add COIN to your DQN loop
=========================

A TorchRL DQN loop written by hand, on CartPole-v1, with dual-COIN exploration
and its default settings. COIN needs two objects: a
:class:`~torchrl_coin.RewardOffset` in the replay buffer and a
:class:`~torchrl_coin.DualCOIN` controller that watches the collected batches and
raises the offset at COIN iterations.
"""

# %%
# The usual TorchRL parts
# -----------------------
# An env with :class:`~torchrl.envs.StepCounter` and
# :class:`~torchrl.envs.RewardSum` (COIN reads the finished episodes' returns
# that ``RewardSum`` writes), a greedy :class:`~torchrl.modules.QValueActor`, a
# collector. No epsilon: COIN explores by making values optimistic.
import matplotlib.pyplot as plt
import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import ScheduleTrigger

GAMMA = 0.99


def make_env(seed: int):
    env = TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))
    env.set_seed(seed)
    return env


# %%
# The COIN parts, and the loop
# ----------------------------
# The offset lives in the replay buffer: raw rewards are stored, ``r - B`` is
# what the loss samples. ``terminal="capped"`` makes a terminal transition pay
# the value of an absorbing state charged the offset up to the typical per-step
# reward (``cap="median"``) and at least the best ending reward found
# (``ending_floor``), so that falling does not become attractive when ``B`` grows
# and a greedy agent does not stop at the first goal it reaches. ``DualCOIN`` with
# no other argument uses its defaults: once learning has begun, the offset is set
# on the task's scale (``B0`` = the median per-step reward, at least 0.5; 1 on
# CartPole, so every shifted step pays at most 0 and a network that starts near 0
# is optimistic), and a COIN iteration happens when the values have converged
# (:class:`~torchrl_coin.coin.ConvergedTrigger`; :doc:`/defaults` says why). This
# loop acts greedily, as the paper's agent does, so that the offset alone
# explores; the package's default acting adds TorchRL's ``EGreedyModule`` after
# the Q-value actor (:doc:`/quickstart`).
def train(frames: int = 4_000, seed: int = 0, **coin_kwargs):
    torch.manual_seed(seed)
    env = make_env(seed)
    qnet = QValueActor(
        MLP(out_features=2, num_cells=[64, 64]), in_keys=["observation"], spec=env.action_spec
    )
    qnet(env.reset())
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    buffer = ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=32, transform=offset)
    coin = DualCOIN(offset, qnet, buffer, gamma=GAMMA, **coin_kwargs)

    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    target_update = SoftUpdate(loss, tau=0.005)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    collector = Collector(
        env,
        qnet,
        frames_per_batch=10,
        total_frames=frames,
        init_random_frames=500,
        auto_register_policy_transforms=False,
    )
    returns, offsets = [], []
    for batch in collector:
        coin.observe(batch)
        buffer.extend(batch)
        for r in batch["next", "episode_reward"][batch["next", "done"]].tolist():
            returns.append(r)
            offsets.append(coin.offset)
        if len(buffer) < 500:
            continue
        for _ in range(batch.numel()):
            sample = buffer.sample()
            value = loss(sample)["loss"]
            optim.zero_grad()
            value.backward()
            optim.step()
            target_update.step()
            coin.observe_loss(sample)
        coin.step()
    collector.shutdown()
    return coin, returns, offsets


coin, returns, offsets = train()
print(coin)
print(f"{len(returns)} episodes, last 10 returns {sum(returns[-10:]) / 10:.1f}")


def show(returns, offsets, title):
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(returns, label="episode return")
    ax.set_xlabel("episode")
    ax.set_ylabel("return")
    ax2 = ax.twinx()
    ax2.step(range(len(offsets)), offsets, color="C1", where="post", label="offset B")
    ax2.set_ylabel("offset B")
    for i in range(1, len(offsets)):  # a COIN iteration: the offset rose
        if offsets[i] > offsets[i - 1]:
            ax.axvline(i, color="C1", alpha=0.3, linestyle=":")
    ax.set_title(title)
    fig.legend(loc="upper left")
    fig.tight_layout()


show(returns, offsets, "defaults")

# %%
# With the defaults, a short run like this one ends before a COIN iteration:
# the offset rises once, from ``eps_b = 0.1`` to the median step's reward, 1,
# when learning begins (the optimistic start), and the converged trigger waits for at least
# 5,000 learner updates and for the values to settle. That is by design: the
# returns of an untrained agent are not converged values, and an iteration then
# would only add noise (the benchmarks measured it).
#
# A fixed schedule, as a second step
# ----------------------------------
# To *see* COIN iterations in a few thousand frames, a
# :class:`~torchrl_coin.coin.ScheduleTrigger` performs one every 10 episodes,
# whatever the returns do. The paper uses a schedule in its Figure 2 for the
# same reason: it makes the dips after each iteration visible. It is a
# demonstration, not a recommendation: on a long run a schedule keeps raising
# the offset after the agent has solved the task.
coin, returns, offsets = train(frames=3_000, trigger=ScheduleTrigger(10))
print(coin)
show(returns, offsets, "ScheduleTrigger(10)")
