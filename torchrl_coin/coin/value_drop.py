"""How far a COIN iteration lowers the values, given the terminal value in force.

Raising the offset from ``B`` to ``B + b`` lowers a value ``k`` steps before a
termination by ``b (1 - gamma^k) / (1 - gamma)`` (the ``k`` shifted rewards) plus
``gamma^k`` times the rise of the absorbing state's charge ``-V_T``. With the closed form
(``-V_T = B / (1 - gamma)``) the two add up to ``b / (1 - gamma)`` for every ``k``
(Lemma 2); with the plain offset (``V_T = 0``), or the capped value where no step pays,
the charge does not rise, and on short episodes the drop is a few ``b``, not
``b / (1 - gamma)``. :func:`iteration_value_drop` averages the drop over a state drawn
uniformly from episodes of the mean length, which is what a probe set of stored
transitions sees.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["iteration_value_drop", "terminal_charge"]


def terminal_charge(reward_offset: Any, offset: float) -> float:
    """``-V_T`` of ``reward_offset``'s terminal mode at offset ``offset``: ``0`` for
    ``"plain"``, the capped value's charge for ``"capped"`` (with its current ``c`` and
    ending floor), ``B / (1 - gamma)`` for ``"closed-form"`` and ``"absorbing"`` (the value
    the learned absorbing state converges to).

    Examples:
        >>> from torchrl_coin import RewardOffset
        >>> round(terminal_charge(RewardOffset(terminal="closed-form", gamma=0.9), 1.0), 6)
        10.0
        >>> terminal_charge(RewardOffset(terminal="plain"), 1.0)
        0.0
    """
    mode = getattr(reward_offset, "terminal", "plain")
    if mode == "plain":
        return 0.0
    if mode == "capped":
        b = torch.tensor(float(offset), dtype=reward_offset.offset.dtype)
        return float(reward_offset.capped_charge(b))
    return float(offset) / (1.0 - float(reward_offset.gamma))


def iteration_value_drop(
    bonus: float, gamma: float, mean_length: float, charge_before: float, charge_after: float
) -> float:
    """The mean value drop of an iteration adding ``bonus``, for a state drawn uniformly
    from episodes of ``mean_length`` steps that end in a termination.

    With ``k`` uniform on ``1..L``: ``bonus * E[(1 - gamma^k) / (1 - gamma)] +
    E[gamma^k] * (charge_after - charge_before)``.

    Examples:
        >>> round(iteration_value_drop(0.5, 0.99, 4, 0.0, 0.0), 4)  # plain: about 2.5 b
        1.2376
        >>> iteration_value_drop(0.5, 0.9, 4, 10.0, 15.0)  # the closed form: b / (1 - gamma)
        5.0
    """
    if not gamma < 1.0:
        raise ValueError(f"iteration_value_drop: gamma must be below 1, got {gamma!r}.")
    length = max(1.0, float(mean_length))
    mean_gk = gamma * (1.0 - gamma**length) / (length * (1.0 - gamma))  # E[gamma^k]
    return bonus * (1.0 - mean_gk) / (1.0 - gamma) + mean_gk * (charge_after - charge_before)
