"""Shared helpers of the exploration modules: argument checks, action formats."""

from __future__ import annotations

import math

import torch
from torchrl.data import Categorical, Composite, OneHot, TensorSpec

from torchrl_coin._numbers import check_positive_int

__all__ = ["check_finite", "check_positive_int", "resolve_action_spec", "write_action"]


def check_finite(owner: str, name: str, value: object, *, positive: bool = False) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = float("nan")
    if not math.isfinite(v) or (positive and v <= 0) or (not positive and v < 0):
        bound = "> 0" if positive else ">= 0"
        raise ValueError(f"{owner}: {name} must be a finite number {bound}, got {value!r}.")
    return v


def resolve_action_spec(owner: str, spec: TensorSpec | None, action_key) -> TensorSpec | None:
    """The action's spec (a ``Categorical`` or ``OneHot``), or ``None`` (categorical output)."""
    if spec is None:
        return None
    if isinstance(spec, Composite):
        spec = spec[action_key]
    if not isinstance(spec, (Categorical, OneHot)):
        raise ValueError(
            f"{owner}: spec must be a Categorical or OneHot action spec (a discrete action "
            f"per Q-value), got {type(spec).__name__}."
        )
    return spec


def write_action(index: torch.Tensor, spec: TensorSpec | None, num_actions: int) -> torch.Tensor:
    """Formats action indices ``[*B]`` as the spec wants: indices, or one-hot ``[*B, A]``."""
    if isinstance(spec, OneHot):
        return torch.nn.functional.one_hot(index, num_actions).to(spec.dtype)
    if isinstance(spec, Categorical):
        return index.to(spec.dtype)
    return index
