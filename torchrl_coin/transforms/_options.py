"""Checks of :class:`~torchrl_coin.RewardOffset`'s options, with errors that say what to pass."""

from __future__ import annotations

import inspect
import math
from collections.abc import Mapping
from typing import Any

from torchrl_coin.transforms._step_cap import CAP_STATISTICS

#: how a terminal transition is valued: ``"plain"`` (the paper's ``r - B``, terminal value
#: 0), ``"closed-form"`` (the converged absorbing value ``-B / (1 - gamma)`` at once),
#: ``"absorbing"`` (a learned absorbing value that lags behind the offset; experimental)
#: and ``"capped"`` (the closed form with the absorbing state charged at most the task's
#: per-step reward)
TERMINAL_MODES = ("plain", "closed-form", "absorbing", "capped")

#: the terminal modes of :class:`~torchrl_coin.RewardOffset`; ``"absorbing"`` is
#: :class:`~torchrl_coin.experimental.AbsorbingRewardOffset`'s
PUBLIC_TERMINAL_MODES = ("plain", "closed-form", "capped")

#: the keyword arguments that only the experimental transform takes
EXPERIMENTAL_OPTIONS = frozenset({"absorbing_tau", "absorbing_clock", "iteration_charge"})

#: what advances the learned absorbing value: every learner update, or every terminal
#: transition the learner samples (see ``AbsorbingRewardOffset.update_absorbing``)
ABSORBING_CLOCKS = ("updates", "terminals", "batches")


def _capped_only(name: str, value: Any, terminal: str, what: str) -> None:
    if value is None:  # the mode's default
        return
    if not isinstance(value, bool):
        raise TypeError(f"RewardOffset: {name} must be a bool, got {value!r}.")
    if value and terminal != "capped":
        raise ValueError(
            f"RewardOffset: {name}=True {what}; terminal={terminal!r} has none, use "
            "terminal='capped'."
        )


def check_offset_options(
    offset: float,
    *,
    terminal: str,
    modes: tuple[str, ...],
    gamma: float | None,
    absorbing_tau: Any,
    absorbing_clock: str,
    cap: str | None,
    ending_floor: Any,
    iteration_charge: Any,
) -> tuple[str, float]:
    """Validates the options of a :class:`~torchrl_coin.RewardOffset` (``modes``: the
    terminal modes its class offers).

    Returns the resolved ``cap`` and the absorbing value's soft-update rate; raises
    ``ValueError`` / ``TypeError`` naming the option to fix. Nothing is built before every
    option passes, so a bad option leaves no half-made transform behind.
    """
    if not math.isfinite(offset):
        raise ValueError(f"RewardOffset: offset must be a finite number, got {offset!r}.")
    if gamma is not None and not (0.0 <= float(gamma) < 1.0):
        raise ValueError(f"RewardOffset: gamma must be in [0, 1), got {gamma!r}.")
    if terminal not in modes:
        if terminal in TERMINAL_MODES:
            raise ValueError(
                f"RewardOffset: terminal={terminal!r} is experimental; build "
                "torchrl_coin.experimental.AbsorbingRewardOffset(terminal=...) instead."
            )
        raise ValueError(f"RewardOffset: terminal must be one of {modes}, got {terminal!r}.")
    if terminal == "absorbing" and gamma is None:
        raise ValueError(
            "RewardOffset(terminal='absorbing') trains its terminal value on the loss's "
            "discount; pass gamma=<your loss's gamma>."
        )
    tau = float(absorbing_tau) if isinstance(absorbing_tau, (int, float)) else math.nan
    if isinstance(absorbing_tau, bool) or not (0.0 < tau <= 1.0):
        raise ValueError(
            f"RewardOffset: absorbing_tau must be in (0, 1] (the target network's "
            f"soft-update rate), got {absorbing_tau!r}."
        )
    if absorbing_clock not in ABSORBING_CLOCKS:
        raise ValueError(
            f"RewardOffset: absorbing_clock must be one of {ABSORBING_CLOCKS}, got "
            f"{absorbing_clock!r}."
        )
    if absorbing_clock != "updates" and terminal != "absorbing":
        raise ValueError(
            f"RewardOffset: absorbing_clock={absorbing_clock!r} paces the learned absorbing "
            f"value, which terminal={terminal!r} does not have; use terminal='absorbing'."
        )
    if cap is not None and cap not in CAP_STATISTICS:
        raise ValueError(f"RewardOffset: cap must be one of {CAP_STATISTICS}, got {cap!r}.")
    if cap not in (None, "largest") and terminal != "capped":
        raise ValueError(
            f"RewardOffset: cap={cap!r} is the per-step reward of terminal='capped'; "
            f"terminal={terminal!r} has none."
        )
    _capped_only("ending_floor", ending_floor, terminal, "raises the capped value's charge")
    _capped_only(
        "iteration_charge", iteration_charge, terminal, "adds to the capped value's charge"
    )
    return (cap or ("median" if terminal == "capped" else "largest")), tau


def refuse_other_class_options(public: bool, kwargs: Mapping[str, Any]) -> None:
    """Refuses, before anything is built, a keyword the class asked for does not take:
    the removed ``terminal_correction`` (its spelling now), and ``public``
    (``RewardOffset`` itself) the experimental options."""
    if "terminal_correction" in kwargs:
        raise ValueError(
            "RewardOffset: terminal_correction=True is spelled terminal='closed-form' "
            "(and False terminal='plain')."
        )
    if public and EXPERIMENTAL_OPTIONS & kwargs.keys():
        names = ", ".join(sorted(EXPERIMENTAL_OPTIONS & kwargs.keys()))
        raise ValueError(
            f"RewardOffset: {names} belong to the experimental terminal values; build "
            "torchrl_coin.experimental.AbsorbingRewardOffset(...) with them instead."
        )


def init_signature(cls: type) -> inspect.Signature:
    """The signature of ``cls(...)`` as its ``__init__`` spells it (``__new__`` takes any
    arguments, to pick the class)."""
    params = list(inspect.signature(cls.__init__).parameters.values())[1:]  # type: ignore[misc]
    return inspect.Signature(params, return_annotation=cls.__name__)
