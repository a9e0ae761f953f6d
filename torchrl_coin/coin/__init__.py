"""The COIN iteration and its parts: triggers (when), bonus rules (how much), targets (where).

* Triggers: :class:`ConvergedTrigger` (the default: Definition 5 for DQN, waiting for
  learning and for the last iteration to be absorbed), :class:`GreedyTDTrigger`,
  :class:`DispersionTrigger` (footnote 5: stable returns), :class:`TDErrorTrigger`
  (Definition 5), :class:`ScheduleTrigger` (every N steps or episodes, Figure 2),
  :class:`OneShotTrigger` (at most once), :class:`AllOf` / :class:`AnyOf` (combinations),
  all subclasses of :class:`Trigger`. :func:`make_trigger` builds one from a name of
  :data:`TRIGGER_NAMES`: ``"converged"``, ``"converged-once"``, ``"dispersion"``,
  ``"greedy-td"``, ``"one-shot"``.
* Bonus rules: :class:`StartBonus` (the default: a share of the start offset),
  :class:`DualBonus` (the paper's ``b_dual``), :class:`ReferenceBonus` (the authors'
  code), :class:`ScaledBonus`, :class:`VanillaBonus`, :class:`ConstantBonus`,
  :class:`CappedBonus`, all subclasses of :class:`BonusRule`; :func:`make_bonus_rule`
  builds one from a name (``"start"``, ``"paper"``, ``"reference"``, ``"scaled"``,
  ``"vanilla"``) or a number.
* Targets: :class:`OffsetTarget` (dual-COIN's offset), :class:`QTableTarget` (a Q-table),
  joined to a trigger and a bonus rule by :class:`COINIteration`.
* :class:`DualCOIN` and its parts: :class:`ScaledStart` (where the offset begins),
  :class:`COINKeys` (keys), :class:`OffsetGuard` (limits), :class:`RewardScale`,
  :class:`OptimismGap`.

Examples:
    >>> from torchrl_coin.coin import ScheduleTrigger, make_trigger
    >>> type(make_trigger("one-shot")).__name__, ScheduleTrigger(3).every
    ('OneShotTrigger', 3)
"""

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
from torchrl_coin.coin.start import ScaledStart
from torchrl_coin.coin.trigger_names import TRIGGER_NAMES, make_trigger
from torchrl_coin.coin.triggers import DispersionTrigger, ScheduleTrigger, TDErrorTrigger, Trigger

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
    "ScaledStart",
    "ScheduleTrigger",
    "StartBonus",
    "TDErrorTrigger",
    "Target",
    "Trigger",
    "VanillaBonus",
    "make_bonus_rule",
    "make_trigger",
]
