"""Argument checks and lookups of :class:`~torchrl_coin.DualCOIN` (one job: refuse what
cannot work, find what the user did not pass)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torchrl.data import Categorical, Composite, OneHot

from torchrl_coin._compat import built_value_estimator
from torchrl_coin.coin.bonus import check_gamma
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


def _check_counts(**counts: Any) -> None:
    """``horizon`` (or ``None``), ``num_states`` and ``num_probe`` are integers >= 1."""
    for name, value in counts.items():
        if value is None and name == "horizon":
            continue
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"DualCOIN: {name} must be an integer >= 1, got {value!r}.")


def _resolve_initial_offset(
    reward_offset: RewardOffset, initial_offset: float | None, eps_b: float
) -> float:
    """The offset to start from: an offset the user set on the ``RewardOffset`` is kept,
    else ``initial_offset``, else the reference's ``eps_b``; never a silent overwrite."""
    current = float(reward_offset.offset)
    if initial_offset is None:
        initial_offset = current if current != 0.0 else eps_b
    elif current != 0.0 and not math.isclose(float(initial_offset), current):
        raise ValueError(
            f"DualCOIN: initial_offset={initial_offset} would overwrite the RewardOffset's "
            f"offset {current}; pass one of them (initial_offset=None keeps the offset)."
        )
    initial_offset = float(initial_offset)
    if not math.isfinite(initial_offset):
        raise ValueError(f"DualCOIN: initial_offset must be finite, got {initial_offset!r}.")
    return initial_offset
