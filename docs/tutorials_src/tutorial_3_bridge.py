"""
Tabular COIN on the bridge problem
==================================

The bridge-crossing MDP of the paper (Figure 1): a bridge of ``H`` cells between
a +10 goal on the left and a +30 goal on the right, with -10 falls above and
below. Greedy Q-learning with zero-initialised values settles for the near +10
goal; vanilla COIN (Algorithm 1) adds ``b = max_s (max_a Q - min_a Q) + eps_b``
to the whole table every few hundred episodes, which makes the untried actions
optimistic again, and the agent finds the +30 goal.

Five copies of the env (one per seed) run as one batched
:class:`~torchrl_coin.envs.BridgeEnv`.
"""

# %%
import matplotlib.pyplot as plt
import torch
from torchrl.envs import StepCounter, TransformedEnv

from torchrl_coin import QTable, TabularCOIN, q_learning_update
from torchrl_coin.envs import BridgeEnv

H, copies, episodes = 15, 5, 1500
env = BridgeEnv(H=H, batch_size=copies, seed=0)
print(env.render())
print(TransformedEnv(BridgeEnv(H=H, seed=0), StepCounter(max_steps=4 * H)).rollout(3))


# %%
# Greedy Q-learning, with and without COIN
# ----------------------------------------
# The loop uses the env's tensor core (``reset_tensors``/``step_tensors``), the
# code under ``env.step``: one call advances all five copies.
def run(use_coin: bool) -> torch.Tensor:
    env = BridgeEnv(H=H, batch_size=copies, seed=0)
    q = QTable(env.num_cells, 4, copies=copies)
    coin = TabularCOIN(q, every_n_episodes=300, eps_b=0.1) if use_coin else None
    returns = torch.zeros(episodes, copies)
    state = env.reset_tensors()
    ep = torch.zeros(copies, dtype=torch.long)
    ret = torch.zeros(copies)
    steps = torch.zeros(copies, dtype=torch.long)
    while bool((ep < episodes).any()):
        action = q.table[torch.arange(copies), state].argmax(-1)  # greedy
        next_state, reward, terminated = env.step_tensors(action)
        td = q_learning_update(q.table, state, action, reward, next_state, terminated, 0.1, 0.99)
        ret += reward
        steps += 1
        done = terminated | (steps >= 4 * H)
        if coin is not None:
            coin.observe(state, td_error=td, done=done)
            coin.step()
        for i in done.nonzero().reshape(-1).tolist():
            if ep[i] < episodes:
                returns[ep[i], i] = ret[i]
            ep[i] += 1
        ret[done] = 0.0
        steps[done] = 0
        state = torch.where(done, env.reset_tensors(done), next_state)
    return returns


curves = {"greedy Q-learning": run(False), "COIN (every 300 episodes)": run(True)}
for name, r in curves.items():
    print(f"{name}: mean return of the last 100 episodes {r[-100:].mean():.1f}")

# %%
# The dips are the COIN iterations: each makes the greedy policy explore.
fig, ax = plt.subplots(figsize=(6.5, 3.5))
for name, r in curves.items():
    smooth = torch.nn.functional.avg_pool1d(r.T.unsqueeze(1), 25, 1).squeeze(1)
    mean, std = smooth.mean(0), smooth.std(0)
    x = torch.arange(mean.numel()) + 25
    ax.plot(x, mean, label=name)
    ax.fill_between(x, mean - 2 * std, mean + 2 * std, alpha=0.2)
ax.set_xlabel("episode")
ax.set_ylabel("return (25-episode mean)")
ax.set_title(f"Bridge H={H}, 5 seeds, mean and 2 std")
ax.legend()
fig.tight_layout()
