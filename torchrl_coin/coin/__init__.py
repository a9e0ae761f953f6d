"""The COIN iteration and its parts: triggers (when), bonus rules (how much), targets (where)."""

from torchrl_coin.coin.bonus import (
    BonusRule,
    CappedBonus,
    ConstantBonus,
    DualBonus,
    ReferenceBonus,
    ScaledBonus,
    StartBonus,
    VanillaBonus,
    make_bonus_rule,
)
from torchrl_coin.coin.combinators import AllOf, AnyOf, OneShotTrigger
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.dual import DualCOIN
from torchrl_coin.coin.greedy_td import GreedyTDTrigger
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.iteration import COINIteration, OffsetTarget, QTableTarget, Target
from torchrl_coin.coin.keys import COINKeys
from torchrl_coin.coin.optimism import OptimismGap
from torchrl_coin.coin.scale import RewardScale
from torchrl_coin.coin.triggers import (
    TRIGGER_NAMES,
    DispersionTrigger,
    ScheduleTrigger,
    TDErrorTrigger,
    Trigger,
    make_trigger,
)

__all__ = [
    "TRIGGER_NAMES",
    "AllOf",
    "AnyOf",
    "BonusRule",
    "COINIteration",
    "COINKeys",
    "CappedBonus",
    "ConstantBonus",
    "ConvergedTrigger",
    "DispersionTrigger",
    "DualBonus",
    "DualCOIN",
    "GreedyTDTrigger",
    "OffsetGuard",
    "OffsetTarget",
    "OneShotTrigger",
    "OptimismGap",
    "QTableTarget",
    "ReferenceBonus",
    "RewardScale",
    "ScaledBonus",
    "ScheduleTrigger",
    "StartBonus",
    "TDErrorTrigger",
    "Target",
    "Trigger",
    "VanillaBonus",
    "make_bonus_rule",
    "make_trigger",
]
