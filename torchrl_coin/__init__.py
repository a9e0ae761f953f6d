"""torchrl-coin: COIN (Continual Optimistic INitialization) exploration for TorchRL.

The public surface:

* :class:`RewardOffset`: a TorchRL ``Transform`` that subtracts the COIN offset from rewards,
  in an env pipeline or in a replay buffer (at sample time).
* :class:`DualCOIN`: the dual-COIN controller (a TorchRL trainer hook, also for hand-written loops).
* :mod:`torchrl_coin.coin`: the COIN iteration and its parts (triggers, bonus rules, targets).
"""

from torchrl_coin.coin import (
    AllOf,
    AnyOf,
    DispersionTrigger,
    DualCOIN,
    OneShotTrigger,
    ScheduleTrigger,
    TDErrorTrigger,
)
from torchrl_coin.transforms import RewardOffset

__version__ = "0.1.0"

__all__ = [
    "AllOf",
    "AnyOf",
    "DispersionTrigger",
    "DualCOIN",
    "OneShotTrigger",
    "RewardOffset",
    "ScheduleTrigger",
    "TDErrorTrigger",
    "__version__",
]
