"""Greedy evaluation of the DQN recipe's Q-network on a separate, seeded env."""

from __future__ import annotations

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import QValueActor

from torchrl_coin.training._fast import lean_greedy_policy
from torchrl_coin.training.config import DQNConfig
from torchrl_coin.training.envs import _env_kwargs, env_horizon, make_env

__all__ = ["GreedyEvaluator"]


class GreedyEvaluator:
    """Greedy episodes on a separate env; evaluation ``i`` seeds it with ``seed + 10_000 + i``."""

    def __init__(
        self, config: DQNConfig, qnet: QValueActor, device: torch.device | str = "cpu"
    ) -> None:
        self.config = config
        # the env hands its observations to the policy on the policy's device
        kwargs = _env_kwargs(config.fast)
        if torch.device(device).type != "cpu":
            kwargs["device"] = torch.device(device)
        self.env = make_env(config.env_id, config.seed + 10_000, **kwargs)
        self.policy = (lean_greedy_policy(qnet) if config.fast else None) or qnet
        limit = env_horizon(config.env_id)
        self.max_steps = limit if limit is not None else 10_000

    @torch.no_grad()
    def evaluate(self, index: int) -> float:
        self.env.set_seed(self.config.seed + 10_000 + index)
        total = 0.0
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(self.config.eval_episodes):
                td = self.env.rollout(self.max_steps, self.policy, break_when_any_done=True)
                total += float(td.get(("next", "reward")).sum())
        return total / self.config.eval_episodes

    def close(self) -> None:
        self.env.close()
