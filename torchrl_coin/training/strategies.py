"""Exploration strategies of the DQN recipe: a registry of small builder functions.

A strategy is a function that takes the run's :class:`~torchrl_coin.training.DQNConfig`
and env and returns a :class:`StrategyParts`: the exploration module placed after the
greedy actor (``None``: act greedily), the reward transforms of the replay buffer, and
optionally a factory of the controller that watches the run (dual-COIN's
:class:`~torchrl_coin.DualCOIN`). :func:`~torchrl_coin.training.train_dqn` looks the
strategy up by name and knows none of them.

Examples:
    >>> from torchrl_coin.training import STRATEGIES, make_env
    >>> from torchrl_coin.training.strategies import get_strategy
    >>> STRATEGIES[:3]
    ('dual-coin', 'egreedy', 'reward-shift')
    >>> from torchrl_coin.training import DQNConfig
    >>> parts = get_strategy("reward-shift").build(DQNConfig(), make_env("CartPole-v1"))
    >>> type(parts.explore).__name__, float(parts.offset.offset)
    ('EGreedyModule', 0.5)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from torchrl.modules import EGreedyModule

from torchrl_coin.coin.bonus import BonusRule, make_bonus_rule
from torchrl_coin.coin.dual import DualCOIN
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.start import ScaledStart
from torchrl_coin.coin.trigger_names import make_trigger
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.experimental.reward_offset import AbsorbingRewardOffset
from torchrl_coin.exploration.boltzmann import BoltzmannModule
from torchrl_coin.transforms.optimistic_norm import OptimisticRewardNormalization
from torchrl_coin.transforms.reward_offset import RewardOffset

if TYPE_CHECKING:
    from torchrl.envs import EnvBase

    from torchrl_coin.training.config import DQNConfig

__all__ = [
    "STRATEGIES",
    "Strategy",
    "StrategyParts",
    "get_strategy",
    "register_strategy",
    "strategy_names",
]


@dataclass
class StrategyParts:
    """What a strategy adds to the DQN pipeline.

    Attributes:
        explore: an exploration module placed after the greedy actor in a
            ``TensorDictSequential`` (``None``: the greedy actor acts alone).
        reads_action_values: ``explore`` reads the actor's ``"action_value"`` (so the
            full ``QValueActor`` acts, not the lean greedy module of the fast path).
        offset: the :class:`~torchrl_coin.RewardOffset` of the replay buffer, or ``None``.
        norm: the :class:`~torchrl_coin.OptimisticRewardNormalization` of the replay
            buffer, or ``None``; it observes the collected batches.
        controller: builds the controller from ``(qnet, replay_buffer, loss, horizon)``
            once those exist, or ``None``. The loop calls its ``observe(batch)``,
            ``observe_loss(sample)`` and ``step()``.
    """

    explore: torch.nn.Module | None = None
    reads_action_values: bool = False
    offset: RewardOffset | None = None
    norm: OptimisticRewardNormalization | None = None
    controller: Callable[..., Any] | None = None


@dataclass(frozen=True)
class Strategy:
    """A registered strategy: its name, builder and the loss it trains with by default."""

    name: str
    build: Callable[[DQNConfig, EnvBase], StrategyParts]
    default_loss: str = "dqn"


_REGISTRY: dict[str, Strategy] = {}


def register_strategy(
    name: str, *, default_loss: str = "dqn"
) -> Callable[[Callable[..., StrategyParts]], Callable[..., StrategyParts]]:
    """Registers ``builder(config, env) -> StrategyParts`` under ``name`` (a decorator).

    Args:
        name: the strategy's name (``DQNConfig.strategy``, ``train --strategy``).

    Keyword Args:
        default_loss: the loss ``DQNConfig(loss="auto")`` resolves to for it
            (``"dqn"`` or ``"all-action"``).
    """
    if default_loss not in ("dqn", "all-action"):
        raise ValueError(
            f"register_strategy: default_loss must be 'dqn' or 'all-action', got {default_loss!r}."
        )

    def deco(builder: Callable[..., StrategyParts]) -> Callable[..., StrategyParts]:
        if name in _REGISTRY:
            raise ValueError(f"register_strategy: a strategy named {name!r} is registered already.")
        _REGISTRY[name] = Strategy(name, builder, default_loss)
        return builder

    return deco


def get_strategy(name: str) -> Strategy:
    """The registered strategy ``name`` (``KeyError`` naming the registered ones if unknown)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(
            f"get_strategy: unknown strategy {name!r}; use one of {strategy_names()}."
        ) from None


def strategy_names() -> tuple[str, ...]:
    """The registered strategies' names, in registration order."""
    return tuple(_REGISTRY)


def _anneal_steps(config: DQNConfig) -> int:
    return max(1, int(config.eps_fraction * config.total_steps))


def _egreedy(config: DQNConfig, env: EnvBase) -> EGreedyModule:
    return EGreedyModule(
        env.action_spec,
        eps_init=config.eps_init,
        eps_end=config.eps_end,
        annealing_num_steps=_anneal_steps(config),
    )


def terminal_mode(config: DQNConfig) -> str:
    """The offset's terminal mode: ``config.terminal``, else ``"capped"``."""
    return config.terminal if config.terminal is not None else "capped"


def trigger_options(config: DQNConfig) -> dict[str, Any]:
    """The named trigger's options: the dispersion settings go to the dispersion triggers."""
    if isinstance(config.trigger, Trigger):
        return {}
    options = dict(config.trigger_options)
    if config.trigger in ("dispersion", "one-shot"):
        options.setdefault("threshold", config.dispersion_threshold)
        options.setdefault("window", config.window)
        options.setdefault("min_episodes_between", config.min_episodes_between)
    return options


def make_offset(offset: float, config: DQNConfig, terminal: str) -> RewardOffset:
    """The run's :class:`~torchrl_coin.RewardOffset` for a terminal mode: the capped value
    with the config's cap and ending floor; the experimental
    :class:`~torchrl_coin.experimental.AbsorbingRewardOffset` where the config asks for a
    learned absorbing value or the iteration charge. Always with gamma (n-step rewards
    need it whatever the terminal mode)."""
    capped = terminal == "capped"
    kwargs: dict[str, Any] = {"terminal": terminal, "gamma": config.gamma}
    if capped:
        kwargs.update(cap=config.terminal_cap, ending_floor=config.terminal_ending_floor)
    charge = capped and config.terminal_iteration_charge
    if terminal == "absorbing" or charge:
        if terminal == "absorbing":
            kwargs.update(absorbing_tau=config.tau, absorbing_clock=config.absorbing_clock)
        return AbsorbingRewardOffset(offset, iteration_charge=charge, **kwargs)
    return RewardOffset(offset, **kwargs)


@register_strategy("dual-coin")
def dual_coin(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """Greedy acting; :class:`~torchrl_coin.DualCOIN` lowers the rewards' offset."""
    # gamma always: n-step rewards need it whatever the terminal mode
    offset = make_offset(0.0, config, terminal_mode(config))

    def controller(qnet, replay_buffer, loss, horizon) -> DualCOIN:
        start: ScaledStart | float = config.eps_b  # the offset starts at eps_b ...
        if config.initial_fraction is not None:  # ... until the scaled start sets it
            start = ScaledStart(
                config.initial_fraction,
                basis=config.start_basis,
                floor=config.start_floor,
                initial=config.eps_b,
                scale_basis=config.scale_basis,
            )
        rule: str | float | BonusRule = config.bonus_rule
        if isinstance(rule, str):
            rule = make_bonus_rule(
                rule,
                gamma=config.gamma,
                horizon=horizon,
                eps_b=config.eps_b,
                fraction=config.bonus_fraction,
                basis=config.scale_basis,
            )
        return DualCOIN(
            offset,
            qnet,
            replay_buffer,
            gamma=config.gamma,
            bonus_rule=rule,
            start=start,
            trigger=make_trigger(config.trigger, **trigger_options(config)),
            loss_module=loss,
            guard=OffsetGuard(
                max_offset=config.max_offset, max_offset_ratio=config.max_offset_ratio
            ),
            seed=config.seed,
        )

    return StrategyParts(offset=offset, controller=controller)


@register_strategy("egreedy")
def egreedy(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """Epsilon-greedy, annealed linearly over ``eps_fraction * total_steps``."""
    return StrategyParts(explore=_egreedy(config, env))


@register_strategy("reward-shift")
def reward_shift(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """A constant offset ``shift`` (Sun et al. 2022) with annealed epsilon-greedy."""
    offset = make_offset(config.shift, config, config.terminal or "plain")
    return StrategyParts(offset=offset, explore=_egreedy(config, env))


@register_strategy("boltzmann")
def boltzmann(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """Boltzmann exploration on the action values, temperature annealed linearly."""
    explore = BoltzmannModule(
        env.action_spec,
        temperature_init=config.temperature_init,
        temperature_end=config.temperature_end,
        annealing_num_steps=_anneal_steps(config),
    )
    return StrategyParts(explore=explore, reads_action_values=True)


@register_strategy("optimistic-norm")
def optimistic_norm(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """Greedy; rewards normalised by the first non-zero reward and shifted by
    ``gamma - 1`` ("Optimistic (norm.)", Machado et al. 2015)."""
    return StrategyParts(norm=OptimisticRewardNormalization(config.gamma))


@register_strategy("greedy")
def greedy(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """Greedy acting on the raw reward: no offset, no exploration (the ablation that
    says what COIN's offset adds to greedy acting and the loss)."""
    return StrategyParts()


@register_strategy("dual-coin-egreedy", default_loss="dqn")
def dual_coin_egreedy(config: DQNConfig, env: EnvBase) -> StrategyParts:
    """Dual-COIN's offset and controller with annealed epsilon-greedy acting: COIN's
    optimism beside the dithering of a constant reward shift's agent (``"reward-shift"``
    is this with a constant offset and no controller)."""
    parts = dual_coin(config, env)
    return StrategyParts(
        explore=_egreedy(config, env), offset=parts.offset, controller=parts.controller
    )


#: the built-in strategies, in the order of the benchmark tables
STRATEGIES: tuple[str, ...] = strategy_names()
