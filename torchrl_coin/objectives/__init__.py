"""Loss modules built on TorchRL's: :class:`AllActionDQNLoss` (the reference code's loss form)."""

from torchrl_coin.objectives.all_action import AllActionDQNLoss, other_actions_mask

__all__ = ["AllActionDQNLoss", "other_actions_mask"]
