"""The parts of one DQN run, built from its config: what :func:`~torchrl_coin.training.train_dqn`
runs.

The env (:func:`~torchrl_coin.training.envs.make_env`), the Q-network, the strategy's
exploration module, reward transforms and controller
(:mod:`~torchrl_coin.training.strategies`), the replay buffer, the loss (TorchRL's
``DQNLoss`` or :class:`~torchrl_coin.objectives.AllActionDQNLoss`), the soft target
update, the optimizer, the update step (compiled with ``config.compile``) and the greedy
evaluator.

Placement follows TorchRL's sota DQN recipe: the env and the replay buffer on the CPU,
the Q-network, the acting policy, the loss and the optimizer on ``config.device``. The
network is moved before the loss is built, so the loss's parameters *are* the network's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin.objectives.all_action import AllActionDQNLoss
from torchrl_coin.training._device import resolve_device
from torchrl_coin.training._fast import adam_kwargs, lean_greedy_policy
from torchrl_coin.training.buffer import make_replay_buffer, stored_keys
from torchrl_coin.training.config import DQNConfig, resolved_loss
from torchrl_coin.training.envs import _env_kwargs, env_horizon, make_env, make_q_network
from torchrl_coin.training.evaluation import GreedyEvaluator
from torchrl_coin.training.state import RunParts
from torchrl_coin.training.strategies import get_strategy
from torchrl_coin.training.target_update import PolyakUpdate

__all__ = ["Pipeline", "build_pipeline", "make_update"]


@dataclass
class Pipeline:
    """The parts of one run, as :func:`build_pipeline` makes them."""

    env: Any
    qnet: Any
    policy: Any
    rb: Any
    loss: Any
    updater: SoftUpdate
    optim: torch.optim.Optimizer
    update: Callable[[TensorDictBase], TensorDictBase]
    device: torch.device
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


def make_update(
    loss: Any,
    optim: torch.optim.Optimizer,
    updater: SoftUpdate,
    *,
    compile: bool = False,
    compile_mode: str | None = None,
) -> Callable[[TensorDictBase], TensorDictBase]:
    """One gradient step on a sampled batch: the loss (it writes the TD errors into the
    batch), backward, the optimizer's step, the target update; returns the loss's output.

    ``compile``: the step
    under ``torch.compile(mode=compile_mode)``, as TorchRL's sota DQN recipe compiles it.
    """

    def update(sample: TensorDictBase) -> TensorDictBase:
        loss_td = loss(sample)
        optim.zero_grad(set_to_none=True)
        loss_td["loss"].backward()
        optim.step()
        updater.step()
        return loss_td

    if compile:
        return torch.compile(update, mode=compile_mode)
    return update


def build_pipeline(config: DQNConfig) -> Pipeline:
    """Env, Q-network, strategy, replay buffer, loss, target update, optimizer, controller."""
    device = resolve_device(config.device)
    env = make_env(config.env_id, config.seed, **_env_kwargs(config.fast))
    horizon = env_horizon(config.env_id)
    qnet = make_q_network(env, config.hidden).to(device)
    strategy = get_strategy(config.strategy).build(config, env)
    # what acts in the collector: the Q-network's greedy action (a lean module on the
    # fast path), then the strategy's exploration module
    lean = config.fast and not strategy.reads_action_values
    actor = (lean_greedy_policy(qnet) if lean else None) or qnet
    explore = strategy.explore
    policy = actor if explore is None else TensorDictSequential(actor, explore)
    policy = policy.to(device)
    offset, norm = strategy.offset, strategy.norm
    rb = make_replay_buffer(config, [offset, norm])
    if resolved_loss(config) == "all-action":
        loss_cls = AllActionDQNLoss
        loss_kwargs = {"other_actions_weight": config.other_actions_weight}
    else:
        loss_cls = DQNLoss
        loss_kwargs = {}
    loss = loss_cls(
        qnet,
        action_space=env.action_spec,
        delay_value=True,
        double_dqn=config.double_dqn,
        **loss_kwargs,
    )
    loss.make_value_estimator(gamma=config.gamma)
    loss = loss.to(device)
    updater = (PolyakUpdate if config.fast else SoftUpdate)(loss, tau=config.tau)
    optim = torch.optim.Adam(loss.parameters(), lr=config.lr, **adam_kwargs(config.fast))
    update = make_update(
        loss,
        optim,
        updater,
        compile=config.compile,
        compile_mode=config.compile_mode,
    )
    # what the replay buffer stores: the keys the loss and the offset read (fast path)
    keys = stored_keys(loss, offset, n_step=config.n_steps > 1) if config.fast else None
    coin = strategy.controller(qnet, rb, loss, horizon) if strategy.controller is not None else None
    evaluator = GreedyEvaluator(config, qnet, device) if config.eval_every > 0 else None
    return Pipeline(
        env, qnet, policy, rb, loss, updater, optim, update, device, coin, explore, offset,
        norm, keys, evaluator,
    )  # fmt: skip
