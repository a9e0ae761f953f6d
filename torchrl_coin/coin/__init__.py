"""The COIN iteration and its parts: triggers (when), bonus rules (how much), targets (where)."""

from torchrl_coin.coin.bonus import (
    BonusRule,
    CappedBonus,
    ConstantBonus,
    DualBonus,
    ReferenceBonus,
    VanillaBonus,
    make_bonus_rule,
)
from torchrl_coin.coin.dual import DualCOIN
from torchrl_coin.coin.iteration import COINIteration, OffsetTarget, QTableTarget, Target
from torchrl_coin.coin.triggers import (
    AllOf,
    AnyOf,
    DispersionTrigger,
    OneShotTrigger,
    ScheduleTrigger,
    TDErrorTrigger,
    Trigger,
    make_trigger,
)

__all__ = [
    "AllOf",
    "AnyOf",
    "BonusRule",
    "COINIteration",
    "CappedBonus",
    "ConstantBonus",
    "DispersionTrigger",
    "DualBonus",
    "DualCOIN",
    "OffsetTarget",
    "OneShotTrigger",
    "QTableTarget",
    "ReferenceBonus",
    "ScheduleTrigger",
    "TDErrorTrigger",
    "Target",
    "Trigger",
    "VanillaBonus",
    "make_bonus_rule",
    "make_trigger",
]
