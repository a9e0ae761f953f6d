"""Experimental parts: options no recommended configuration uses, kept for the benchmarks
that measure them. Their behaviour may change without notice.

* :class:`AbsorbingRewardOffset`: :class:`~torchrl_coin.RewardOffset` with a learned
  absorbing terminal value (``terminal="absorbing"``) and the capped value's
  ``iteration_charge``.
"""

from torchrl_coin.experimental.reward_offset import AbsorbingRewardOffset

__all__ = ["AbsorbingRewardOffset"]
