"""Loss modules built on TorchRL's: :class:`AllActionDQNLoss` (the reference code's loss form)
and :class:`SnapshotAnchorDQNLoss` (untaken actions held at a snapshot of Q)."""

from torchrl_coin.objectives.all_action import AllActionDQNLoss, other_actions_mask
from torchrl_coin.objectives.anchored import SnapshotAnchorDQNLoss, shift_values

__all__ = ["AllActionDQNLoss", "SnapshotAnchorDQNLoss", "other_actions_mask", "shift_values"]
