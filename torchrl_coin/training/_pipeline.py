"""The parts of one DQN run, built from its config: what :func:`~torchrl_coin.training.train_dqn`
runs.

The env (:func:`~torchrl_coin.training.envs.make_env`), the Q-network, the strategy's
exploration module, reward transforms and controller
(:mod:`~torchrl_coin.training.strategies`), the replay buffer, the loss (TorchRL's
``DQNLoss`` or :class:`~torchrl_coin.objectives.AllActionDQNLoss`, or their fast-path
forms), the soft target update, the optimizer and the greedy evaluator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.objectives import DQNLoss

from torchrl_coin.objectives.all_action import AllActionDQNLoss
from torchrl_coin.training._fast import (
    FastAllActionDQNLoss,
    FastDQNLoss,
    adam_kwargs,
    lean_greedy_policy,
)
from torchrl_coin.training.buffer import make_replay_buffer, stored_keys
from torchrl_coin.training.config import DQNConfig, resolved_loss
from torchrl_coin.training.envs import _env_kwargs, env_horizon, make_env, make_q_network
from torchrl_coin.training.evaluation import GreedyEvaluator
from torchrl_coin.training.state import RunParts
from torchrl_coin.training.strategies import get_strategy
from torchrl_coin.training.target_update import PolyakUpdate

__all__ = ["Pipeline", "build_pipeline"]


@dataclass
class Pipeline:
    """The parts of one run, as :func:`build_pipeline` makes them."""

    env: Any
    qnet: Any
    policy: Any
    rb: Any
    loss: Any
    updater: PolyakUpdate
    optim: torch.optim.Optimizer
    grads_of: list | None
    coin: Any
    explore: Any
    offset: Any
    norm: Any
    stored_keys: list | None
    evaluator: GreedyEvaluator | None

    def parts(self) -> RunParts:
        return RunParts(
            self.loss,
            self.optim,
            self.rb,
            self.coin,
            self.explore,
            self.offset,
            self.norm,
            self.stored_keys,
        )


def build_pipeline(config: DQNConfig) -> Pipeline:
    """Env, Q-network, strategy, replay buffer, loss, target update, optimizer, controller."""
    env = make_env(config.env_id, config.seed, **_env_kwargs(config.fast))
    horizon = env_horizon(config.env_id)
    qnet = make_q_network(env, config.hidden)
    strategy = get_strategy(config.strategy).build(config, env)
    # what acts in the collector: the Q-network's greedy action (a lean module on the
    # fast path), then the strategy's exploration module
    lean = config.fast and not strategy.reads_action_values
    actor = (lean_greedy_policy(qnet) if lean else None) or qnet
    explore = strategy.explore
    policy = actor if explore is None else TensorDictSequential(actor, explore)
    offset, norm = strategy.offset, strategy.norm
    rb = make_replay_buffer(config, [offset, norm])
    if resolved_loss(config) == "all-action":
        loss_cls = FastAllActionDQNLoss if config.fast else AllActionDQNLoss
        loss_kwargs = {"other_actions_weight": config.other_actions_weight}
    else:
        loss_cls = FastDQNLoss if config.fast else DQNLoss
        loss_kwargs = {}
    loss = loss_cls(
        qnet,
        action_space=env.action_spec,
        delay_value=True,
        double_dqn=config.double_dqn,
        **loss_kwargs,
    )
    loss.make_value_estimator(gamma=config.gamma)
    updater = PolyakUpdate(loss, tau=config.tau)
    optim = torch.optim.Adam(loss.parameters(), lr=config.lr, **adam_kwargs(config.fast))
    # fast path: the optimizer's parameters, whose gradients each update clears
    # (Optimizer.zero_grad's wrappers: ~10 us an update, benchmarks/update_pieces.py)
    grads_of = [p for g in optim.param_groups for p in g["params"]] if config.fast else None
    # what the replay buffer stores: the keys the loss and the offset read (fast path)
    keys = stored_keys(loss, offset, n_step=config.n_steps > 1) if config.fast else None
    coin = strategy.controller(qnet, rb, loss, horizon) if strategy.controller is not None else None
    evaluator = GreedyEvaluator(config, qnet) if config.eval_every > 0 else None
    return Pipeline(
        env, qnet, policy, rb, loss, updater, optim, grads_of, coin, explore, offset, norm,
        keys, evaluator,
    )  # fmt: skip
