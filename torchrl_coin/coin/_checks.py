"""Argument checks and lookups of :class:`~torchrl_coin.DualCOIN` (one job: refuse what
cannot work, find what the user did not pass)."""

from __future__ import annotations

from typing import Any

import torch
from torchrl.data import Categorical, Composite, OneHot

from torchrl_coin._compat import built_value_estimator
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["loss_discount"]


def _check_not_distributional(value_network: Any) -> None:
    """C51-style networks are rejected: their support cannot follow a growing offset."""
    from torchrl.modules import DistributionalQValueActor, DistributionalQValueModule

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


def _trigger_options(
    trigger: Any,
    options: dict[str, Any] | None,
    dispersion_threshold: float | None,
    window: int | None,
    min_episodes_between: int | None,
) -> dict[str, Any]:
    """The named trigger's options; the three dispersion shortcuts map onto them."""
    out = dict(options or {})
    for name, value in (
        ("threshold", dispersion_threshold),
        ("window", window),
        ("min_episodes_between", min_episodes_between),
    ):
        if value is not None:
            out[name] = value
    if isinstance(trigger, Trigger) and out:
        raise ValueError(
            f"DualCOIN: trigger options {out} were given beside a {type(trigger).__name__} "
            "object; its options are its own: set them when you build the trigger."
        )
    if trigger in ("converged", "converged-once") and (
        dispersion_threshold is not None or window is not None or min_episodes_between is not None
    ):
        raise ValueError(
            "DualCOIN: dispersion_threshold, window and min_episodes_between are options of "
            f"the dispersion triggers, not of trigger={trigger!r}; pass trigger_options=... instead."
        )
    return out
