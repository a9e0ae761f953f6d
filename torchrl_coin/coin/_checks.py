"""Argument checks and lookups of :class:`~torchrl_coin.DualCOIN` (one job: refuse what
cannot work, find what the user did not pass)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torchrl.data import Categorical, Composite, OneHot  # type: ignore[import-untyped]

from torchrl_coin._compat import built_value_estimator
from torchrl_coin.coin.bonus import BonusRule, StartBonus, check_gamma
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.keys import COINKeys
from torchrl_coin.coin.start import ScaledStart, resolve_initial_offset
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["check_can_iterate", "check_parts", "loss_discount"]


def _check_not_distributional(value_network: Any) -> None:
    """C51-style networks are rejected: their support cannot follow a growing offset."""
    from torchrl.modules import (  # type: ignore[import-untyped]
        DistributionalQValueActor,
        DistributionalQValueModule,
    )

    modules = value_network.modules() if isinstance(value_network, torch.nn.Module) else []
    if any(isinstance(m, (DistributionalQValueActor, DistributionalQValueModule)) for m in modules):
        raise ValueError(
            "DualCOIN: distributional value networks (C51, DistributionalDQNLoss) are not "
            "supported: the offset lowers every return by B / (1 - gamma), which moves the "
            "return distribution off the fixed support [v_min, v_max] and the projection "
            "clips it there, so the values cannot become optimistic. Use DQNLoss with a "
            "QValueActor (Double DQN, n-step returns and prioritized replay all work)."
        )


def _check_discrete(value_network: Any) -> None:
    """Raises a ``ValueError`` if the network declares a non-discrete action spec."""
    spec = getattr(value_network, "spec", None)
    if isinstance(spec, Composite):
        spec = spec.get("action", None)
    if spec is None:
        return
    if (
        not isinstance(spec, (OneHot, Categorical))
        and not getattr(spec, "domain", "") == "discrete"
    ):
        raise ValueError(
            "DualCOIN: the value network's action spec must be discrete (OneHot or "
            f"Categorical) as in DQN, got {type(spec).__name__}. COIN needs a Q-value per action."
        )


def loss_discount(loss_module: Any) -> float | None:
    """The discount factor of a TorchRL loss's value estimator (``None`` if it has none)."""
    if loss_module is None:
        return None
    gamma = getattr(built_value_estimator(loss_module), "gamma", None)
    if gamma is None:
        return None
    value = float(gamma.item() if isinstance(gamma, torch.Tensor) else gamma)
    return float(f"{value:.7g}")  # a float32 buffer's 0.9900000095 is the 0.99 it was given


def _find_offset(replay_buffer: Any) -> RewardOffset:
    transform = getattr(replay_buffer, "transform", None)
    stack = [transform] if transform is not None else []
    while stack:
        t = stack.pop(0)
        if isinstance(t, RewardOffset):
            return t
        stack.extend(getattr(t, "transforms", []) or [])
    raise ValueError(
        "DualCOIN.from_loss: no RewardOffset among the replay buffer's transforms; build the "
        "buffer with ReplayBuffer(..., transform=RewardOffset(...)) or pass reward_offset=..."
    )


def _check_gammas(gamma: float, reward_offset: RewardOffset, loss_module: Any) -> float:
    """The controller's discount, checked against the offset's and the loss's: Lemma 2
    holds only when the three agree (an offset without ``gamma`` gets the controller's:
    :class:`~torchrl_coin.DualCOIN` sets it once every argument has passed)."""
    gamma = check_gamma("DualCOIN", gamma)
    if reward_offset.gamma is not None and not math.isclose(
        reward_offset.gamma, gamma, rel_tol=1e-6
    ):
        raise ValueError(
            f"DualCOIN: gamma={gamma} differs from the RewardOffset's gamma="
            f"{reward_offset.gamma}; use the loss's discount factor for both."
        )
    loss_gamma = loss_discount(loss_module)
    if loss_gamma is not None and not math.isclose(loss_gamma, gamma, rel_tol=1e-6):
        raise ValueError(
            f"DualCOIN: gamma={gamma} differs from the loss's value estimator gamma="
            f"{loss_gamma}; Lemma 2 needs the loss's discount: build it with "
            "DualCOIN.from_loss(loss, ...) or pass gamma=<the loss's gamma>."
        )
    return gamma


def _loss_gamma(loss_module: Any, owner: str) -> float:
    """The loss's discount, or a ``ValueError`` that says how to give it one."""
    gamma = loss_discount(loss_module)
    if gamma is None:
        raise ValueError(
            f"{owner}: the loss has no value estimator with a gamma; call "
            "loss.make_value_estimator(gamma=...) first, or use DualCOIN(..., gamma=...)."
        )
    return gamma


def _make_start(start: Any) -> ScaledStart | None:
    """The start rule of ``start=``: ``"scaled"`` is ``ScaledStart()``; a number or
    ``None`` is no scaled start."""
    if isinstance(start, ScaledStart):
        return start
    if isinstance(start, str) and start == "scaled":
        return ScaledStart()
    if start is None or (isinstance(start, (int, float)) and not isinstance(start, bool)):
        return None
    raise ValueError(
        "DualCOIN: start must be 'scaled' (the default), a ScaledStart, a number (the "
        f"offset to begin from, no scaled start) or None (no scaled start), got {start!r}."
    )


def _start_offset(reward_offset: RewardOffset, start: Any, rule: ScaledStart | None) -> float:
    """The offset at construction: a number given as ``start``, the rule's ``initial``,
    else the RewardOffset's own or 0.1 (:func:`~torchrl_coin.coin.start.resolve_initial_offset`)."""
    initial = rule.initial if rule is not None else (None if start is None else float(start))
    return resolve_initial_offset(float(reward_offset.offset), initial)


def check_parts(reward_offset: Any, value_network: Any, guard: Any, keys: Any) -> None:
    """The controller's parts are of the kinds it can drive: a :class:`RewardOffset`, a
    value network of discrete actions (not distributional), an ``OffsetGuard`` and a
    ``COINKeys`` (or ``None``)."""
    if not isinstance(reward_offset, RewardOffset):
        raise ValueError(
            "DualCOIN: reward_offset must be a torchrl_coin.RewardOffset (the transform of "
            f"your replay buffer), got {type(reward_offset).__name__}."
        )
    if guard is not None and not isinstance(guard, OffsetGuard):
        raise ValueError(f"DualCOIN: guard must be an OffsetGuard or None, got {guard!r}.")
    if keys is not None and not isinstance(keys, COINKeys):
        raise ValueError(f"DualCOIN: keys must be a COINKeys or None, got {keys!r}.")
    _check_discrete(value_network)
    _check_not_distributional(value_network)


def check_can_iterate(
    base_rule: BonusRule,
    rule: BonusRule,
    trigger: Trigger,
    start: ScaledStart | None,
    value_network: Any,
    replay_buffer: Any,
) -> None:
    """Refuses a bonus rule or trigger that could never act with the parts given: the
    start-sized bonus without a scaled start, Q-value reads or convergence measurements
    without a value network and a replay buffer. ``base_rule`` is ``rule`` without a
    ``CappedBonus`` around it."""
    if isinstance(base_rule, StartBonus) and start is None:
        raise ValueError(
            "DualCOIN: bonus_rule='start' sizes each bonus by the start offset that a "
            "scaled start sets, and start=None (or a number) asks for no scaled start, "
            "so no iteration could ever add anything. Pass start=ScaledStart() (the "
            "default), or a bonus_rule that does not need a start (a number, 'scaled', "
            "DualBonus, 'reference')."
        )
    if rule.needs_q_values and (value_network is None or replay_buffer is None):
        raise ValueError(
            "DualCOIN: this bonus rule reads Q-values of visited states, so it needs the "
            "value_network and the replay_buffer; pass both, or a constant bonus_rule."
        )
    if trigger.uses_convergence and (value_network is None or replay_buffer is None):
        raise ValueError(
            "DualCOIN: the converged trigger measures the values of probe states from the "
            "replay buffer, so it needs the value_network and the replay_buffer."
        )
