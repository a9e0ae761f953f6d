"""A guard on the offset: how large dual-COIN may make ``B``."""

from __future__ import annotations

from dataclasses import dataclass

from torchrl_coin._numbers import check_nonnegative

__all__ = ["OffsetGuard"]


@dataclass(frozen=True)
class OffsetGuard:
    """Caps the offset: a bonus that would cross the limit is cut, at the limit iterations stop.

    Args:
        max_offset (float, optional): an absolute limit on ``B``. Defaults to none.
        max_offset_ratio (float, optional): a limit relative to the reward scale,
            ``max_offset_ratio * max |r|`` with ``max |r|`` the largest absolute raw
            reward observed so far. With ratio 1 shifted rewards never fall below
            ``-2 max |r|``: the offset stays within the reward range instead of drowning
            it (the runaway of a stuck agent that keeps firing a dispersion trigger).
            Defaults to none.

    Examples:
        >>> from torchrl_coin.coin import OffsetGuard
        >>> OffsetGuard(max_offset=5.0, max_offset_ratio=1.0).limit(reward_scale=2.0)
        2.0
        >>> OffsetGuard().limit(reward_scale=2.0) is None
        True
    """

    max_offset: float | None = None
    max_offset_ratio: float | None = None

    def __post_init__(self) -> None:
        for name in ("max_offset", "max_offset_ratio"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, check_nonnegative("OffsetGuard", name, value))

    def limit(self, reward_scale: float) -> float | None:
        """The largest offset allowed now (``None``: no limit)."""
        limits = []
        if self.max_offset is not None:
            limits.append(self.max_offset)
        if self.max_offset_ratio is not None:
            limits.append(self.max_offset_ratio * reward_scale)
        return min(limits) if limits else None
