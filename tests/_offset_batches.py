"""Crafted transition batches and a small DQN controller for the terminal-mode tests."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer

from torchrl_coin import DualCOIN, RewardOffset


def transitions(rewards, terminated) -> TensorDict:
    """A replay-buffer batch of ``len(rewards)`` transitions with these rewards and flags."""
    n = len(rewards)
    return TensorDict(
        {
            "next": {
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(n, 1),
                "terminated": torch.tensor(terminated).reshape(n, 1),
            }
        },
        batch_size=[n],
    )


def dqn_loss(gamma: float, in_features: int = 3, hidden: int = 8):
    """TorchRL's ``DQNLoss`` (with a target network) on a tiny two-action Q-network."""
    from torchrl.modules import MLP, QValueActor
    from torchrl.objectives import DQNLoss

    qnet = QValueActor(
        MLP(in_features=in_features, out_features=2, num_cells=[hidden]),
        in_keys=["observation"],
        spec=OneHot(2),
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=gamma)
    return loss


def controller(offset: RewardOffset, gamma: float) -> DualCOIN:
    """``DualCOIN.from_loss`` on a tiny Q-network's ``DQNLoss``, ``offset`` in its buffer."""
    loss = dqn_loss(gamma)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=offset)
    return DualCOIN.from_loss(loss, rb, bonus_rule=0.5, trigger="one-shot", start=None)


def written(offset: RewardOffset, batch: TensorDict) -> TensorDict:
    """``batch`` written to a replay buffer holding ``offset`` (``extend`` calls the
    transform's inverse, where it gathers its statistics), then sampled (its forward)."""
    offset.inv(batch)
    return offset(batch.clone())


def collected(n: int, g: torch.Generator, features: int = 3, p_done: float = 0.3) -> TensorDict:
    """A collected batch of ``n`` random frames of a two-action env with ``features``
    observations: terminal where done (no truncation), with episode returns."""
    done = torch.rand(n, 1, generator=g) < p_done
    return TensorDict(
        {
            "observation": torch.randn(n, features, generator=g),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,), generator=g), 2),
            "next": {
                "observation": torch.randn(n, features, generator=g),
                "reward": torch.randn(n, 1, generator=g),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
                "episode_reward": torch.randn(n, 1, generator=g),
            },
        },
        [n],
    )
