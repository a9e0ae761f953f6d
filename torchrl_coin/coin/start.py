"""The start rule: the offset a dual-COIN run begins from.

The reference code starts the cumulative offset at ``eps_b = 0.1`` whatever the task. A
*scaled start* instead sets it, once learning has begun, on the task's own scale: with
the default the median per-step reward of the first 10,000 steps, so that the shifted
reward of a typical step is at most 0 and every value a network starts near 0 is
optimistic (:doc:`/defaults` says why). :class:`ScaledStart` holds the rule and its one
piece of state (whether the start is set); the controller
(:class:`~torchrl_coin.DualCOIN`) feeds it the :class:`~torchrl_coin.coin.RewardScale`
it observes.
"""

from __future__ import annotations

import math
from typing import Any

from torchrl_coin._numbers import check_nonnegative
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.iteration import OffsetTarget
from torchrl_coin.coin.scale import SCALE_BASES, START_BASES, RewardScale

__all__ = ["DEFAULT_INITIAL_OFFSET", "ScaledStart", "resolve_initial_offset"]

#: the offset at construction where neither the user nor the RewardOffset set one (the
#: reference code's initial ``eps_b``)
DEFAULT_INITIAL_OFFSET = 0.1


def resolve_initial_offset(current: float, initial: float | None, owner: str = "DualCOIN") -> float:
    """The offset to begin from: ``initial``; with ``None`` the RewardOffset's ``current``
    offset where it is non-zero, else :data:`DEFAULT_INITIAL_OFFSET`. An ``initial`` that
    differs from a non-zero ``current`` raises: an offset is never silently overwritten.

    Examples:
        >>> resolve_initial_offset(0.0, None), resolve_initial_offset(0.7, None)
        (0.1, 0.7)
        >>> resolve_initial_offset(0.0, 0.3)
        0.3
    """
    if initial is None:
        initial = current if current != 0.0 else DEFAULT_INITIAL_OFFSET
    elif current != 0.0 and not math.isclose(float(initial), current):
        raise ValueError(
            f"{owner}: initial={initial} would overwrite the RewardOffset's offset {current}; "
            "set one of them (ScaledStart(initial=None) or start=None keeps the offset)."
        )
    value = float(initial)
    if not math.isfinite(value):
        raise ValueError(f"{owner}: the initial offset must be finite, got {initial!r}.")
    return value


class ScaledStart:
    """Sets the offset once, when learning has begun, on the task's scale.

    Until then the offset is ``initial``. Once the learner has made an update and the
    scale is known, the start offset ``B0`` is ``fraction`` times what ``basis`` says
    (:meth:`RewardScale.start_offset`), at least ``floor``, at most the guard's limit;
    where nothing gives a scale (a sparse task whose median step pays 0) the initial
    offset stays, raised to ``floor``. ``B0`` is what ``bonus_rule="start"`` sizes each
    bonus by (:class:`~torchrl_coin.coin.StartBonus`).

    Args:
        fraction (float, optional): ``B0`` in units of the basis. Defaults to ``1.0``.

    Keyword Args:
        basis (str, optional): what sizes ``B0``: ``"median"`` (default: the median
            non-terminal reward of the first 10,000 steps), ``"nonterminal"`` (the largest
            non-terminal reward), ``"bound"`` (``(1 - gamma)`` times the optimism bound) or
            ``None`` (``(1 - gamma)`` times the value scale on ``scale_basis``).
        floor (float, optional): the least start offset. Defaults to ``0.5``; ``None``:
            no floor.
        initial (float, optional): the offset until the start is set. Defaults to
            ``None``: the RewardOffset's own offset where it holds one, else ``0.1``.
        scale_basis (str, optional): ``"return"`` (default) or ``"reward"``: the value
            scale (:meth:`RewardScale.value_scale`) that ``basis=None`` and the converged
            trigger's measurements use.

    Examples:
        >>> import torch
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> from torchrl_coin.coin import ScaledStart
        >>> start = ScaledStart(fraction=1.0, basis="nonterminal", floor=0.2)
        >>> coin = DualCOIN(RewardOffset(terminal="plain"), None, None, gamma=0.9,
        ...                 trigger="one-shot", start=start)
        >>> round(coin.offset, 4), start.ready  # the initial offset until learning begins
        (0.1, False)
        >>> coin.scale.observe(rewards=torch.tensor([1.0, 0.0]),
        ...                    terminated=torch.tensor([False, True]))
        >>> coin.observe_loss()  # the first update
        >>> coin.step() is None, start.ready, coin.offset  # B0 = the largest step reward
        (True, True, 1.0)
    """

    def __init__(
        self,
        fraction: float = 1.0,
        *,
        basis: str | None = "median",
        floor: float | None = 0.5,
        initial: float | None = None,
        scale_basis: str = "return",
    ) -> None:
        self.fraction = check_nonnegative("ScaledStart", "fraction", fraction)
        if basis not in START_BASES:
            raise ValueError(
                "ScaledStart: basis must be 'median', 'nonterminal', 'bound' or None (the "
                f"scale_basis), got {basis!r}."
            )
        self.basis = basis
        self.floor = None if floor is None else check_nonnegative("ScaledStart", "floor", floor)
        if initial is not None:
            initial = float(initial)
            if not math.isfinite(initial):
                raise ValueError(f"ScaledStart: initial must be finite, got {initial!r}.")
        self.initial = initial
        if scale_basis not in SCALE_BASES:
            raise ValueError(
                f"ScaledStart: scale_basis must be one of {SCALE_BASES}, got {scale_basis!r}."
            )
        self.scale_basis = scale_basis
        self.ready = False  # the start offset is set

    def offset(self, scale: RewardScale, gamma: float, current: float) -> float | None:
        """The start offset to set now, or ``None`` (not yet: :attr:`ready` stays false;
        or the ``current`` offset is the start: :attr:`ready` turns true). Sets
        ``scale.start_offset_value`` where the current offset is the start."""
        ready, b0 = scale.start_offset(gamma, self.fraction, self.basis, self.scale_basis)
        self.ready = ready
        if b0 is None:  # nothing to scale by: the initial offset is the start ...
            if not ready:
                return None
            if self.floor is None or current >= self.floor:
                scale.start_offset_value = current
                return None
            b0 = current  # ... raised to the floor
        if self.floor is not None:
            b0 = max(b0, self.floor)
        return b0

    def apply(
        self,
        scale: RewardScale,
        gamma: float,
        target: OffsetTarget,
        guard: OffsetGuard,
    ) -> float | None:
        """Sets the start offset through ``target`` (cut to the guard's limit) once the
        scale allows; returns the offset set, or ``None``."""
        b0 = self.offset(scale, gamma, target.value)
        if b0 is None:
            return None
        if guard.max_offset is not None or guard.max_offset_ratio is not None:
            limit = guard.limit(scale.reward_scale)
            if limit is not None:
                b0 = min(b0, limit)
        target.set(b0)
        scale.start_offset_value = float(b0)
        return b0

    def state_dict(self) -> dict[str, Any]:
        return {"ready": self.ready}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.ready = bool(state_dict.get("ready", True))

    def __repr__(self) -> str:
        return (
            f"ScaledStart(fraction={self.fraction}, basis={self.basis!r}, floor={self.floor}, "
            f"initial={self.initial}, scale_basis={self.scale_basis!r})"
        )
