"""The attributes :class:`~torchrl_coin.DualCOIN` sets and its mixins read, declared once
for type checkers (the mixins are parts of one class, not classes of their own)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch

    from torchrl_coin.coin.iteration import COINIteration, OffsetTarget
    from torchrl_coin.coin.keys import COINKeys
    from torchrl_coin.coin.optimism import OptimismGap
    from torchrl_coin.coin.probes import ValueProbe
    from torchrl_coin.coin.scale import RewardScale
    from torchrl_coin.coin.triggers import Trigger
    from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["DualAttributes"]


class DualAttributes:
    """Annotations only: what :class:`~torchrl_coin.DualCOIN`'s constructor sets."""

    reward_offset: RewardOffset
    value_network: Any
    replay_buffer: Any
    loss_module: Any
    gamma: float
    keys: COINKeys
    scale: RewardScale
    scale_basis: str
    start_basis: str | None
    num_states: int
    probe: ValueProbe
    optimism: OptimismGap
    generator: torch.Generator
    target: OffsetTarget
    coin: COINIteration
    frames: int
    episodes: int
    updates: int
    _tracks_scale: bool
    _next_subkeys: Any
    _recent: int
    _check_every: int
    _next_check: int
    _value_drop: str
    _bootstrap: str

    if TYPE_CHECKING:

        @property
        def trigger(self) -> Trigger: ...

        @property
        def iterations(self) -> int: ...

        @property
        def offset(self) -> float: ...
