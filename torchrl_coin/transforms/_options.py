"""Checks of :class:`~torchrl_coin.RewardOffset`'s options, with errors that say what to pass."""

from __future__ import annotations

import math
from typing import Any

from torchrl_coin.transforms._step_cap import CAP_STATISTICS

#: how a terminal transition is valued: ``"plain"`` (the paper's ``r - B``, terminal value
#: 0), ``"closed-form"`` (the converged absorbing value ``-B / (1 - gamma)`` at once),
#: ``"absorbing"`` (a learned absorbing value that lags behind the offset) and ``"capped"``
#: (the closed form with the absorbing state charged at most the task's per-step reward)
TERMINAL_MODES = ("plain", "closed-form", "absorbing", "capped")

#: what advances the learned absorbing value: every learner update, or every terminal
#: transition the learner samples (see :meth:`RewardOffset.update_absorbing`)
ABSORBING_CLOCKS = ("updates", "terminals", "batches")


def _capped_only(name: str, value: Any, terminal: str, what: str) -> None:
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
    terminal_correction: bool,
    terminal: str | None,
    gamma: float | None,
    absorbing_tau: Any,
    absorbing_clock: str,
    cap: str,
    ending_floor: Any,
    iteration_charge: Any,
) -> tuple[str, float]:
    """Validates the options of a :class:`~torchrl_coin.RewardOffset`.

    Returns the resolved terminal mode and the absorbing value's soft-update rate; raises
    ``ValueError`` / ``TypeError`` naming the option to fix. Nothing is built before every
    option passes, so a bad option leaves no half-made transform behind.
    """
    if not math.isfinite(offset):
        raise ValueError(f"RewardOffset: offset must be a finite number, got {offset!r}.")
    if gamma is not None and not (0.0 <= float(gamma) < 1.0):
        raise ValueError(f"RewardOffset: gamma must be in [0, 1), got {gamma!r}.")
    if terminal is None:
        terminal = "closed-form" if terminal_correction else "plain"
    elif terminal_correction and terminal != "closed-form":
        raise ValueError(
            f"RewardOffset: terminal_correction=True is terminal='closed-form', but "
            f"terminal={terminal!r} was passed too; pass only terminal=..."
        )
    if terminal not in TERMINAL_MODES:
        raise ValueError(
            f"RewardOffset: terminal must be one of {TERMINAL_MODES}, got {terminal!r}."
        )
    if terminal != "plain" and gamma is None:
        raise ValueError(
            f"RewardOffset(terminal={terminal!r}) needs the discount factor; "
            "pass gamma=<your loss's gamma>."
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
    if cap not in CAP_STATISTICS:
        raise ValueError(f"RewardOffset: cap must be one of {CAP_STATISTICS}, got {cap!r}.")
    if cap != "largest" and terminal != "capped":
        raise ValueError(
            f"RewardOffset: cap={cap!r} is the per-step reward of terminal='capped'; "
            f"terminal={terminal!r} has none."
        )
    _capped_only("ending_floor", ending_floor, terminal, "raises the capped value's charge")
    _capped_only(
        "iteration_charge", iteration_charge, terminal, "adds to the capped value's charge"
    )
    return terminal, tau
