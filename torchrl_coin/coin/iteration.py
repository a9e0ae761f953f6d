"""The COIN iteration: trigger (when), bonus rule (how much), target (where).

One mechanism serves both variants of the paper:

* vanilla COIN (Algorithm 1): the target is a Q-table, ``Q <- Q + b``
  (:class:`QTableTarget`, used by :class:`~torchrl_coin.TabularCOIN`);
* dual-COIN (Section 5): the target is the reward offset, ``B <- B + b``, so the
  learner sees ``r - B`` (:class:`OffsetTarget`, used by :class:`~torchrl_coin.DualCOIN`).

:class:`COINIteration` owns the trigger, the rule and the target, and counts the
iterations. The controllers around it only feed signals and supply the
Q-values of visited states.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import torch

from torchrl_coin.coin.bonus import BonusRule
from torchrl_coin.coin.triggers import Trigger

__all__ = ["COINIteration", "OffsetTarget", "QTableTarget", "Target"]


class Target:
    """Where a bonus goes. ``apply(b)`` adds it; ``value`` reports the cumulative effect."""

    def apply(self, bonus: float) -> None:
        raise NotImplementedError


class OffsetTarget(Target):
    """Dual-COIN: raises a :class:`~torchrl_coin.RewardOffset`'s offset by ``b``.

    The one writer of the offset buffer for :class:`~torchrl_coin.DualCOIN`: a bonus
    (:meth:`apply`), a start or a limit (:meth:`set`) and a checkpoint (:meth:`load`)
    all go through it. It keeps the offset's value on the host (:attr:`value`), read back
    from the buffer only when the buffer changed since (its in-place version counter
    says so: someone else wrote it, or a bonus was added on the device), so asking for
    the offset costs no host read while it stays.

    Examples:
        >>> from torchrl_coin import RewardOffset
        >>> target = OffsetTarget(RewardOffset())
        >>> target.set(0.5); target.apply(0.25)
        >>> target.value, target.reward_offset.offset
        (0.75, tensor(0.7500))
    """

    def __init__(self, reward_offset: Any) -> None:
        offset = getattr(reward_offset, "offset", None)
        if not isinstance(offset, torch.Tensor) or offset.ndim != 0:
            raise ValueError(
                "OffsetTarget: expected a RewardOffset (an object with a 0-d tensor "
                f"`.offset`), got {type(reward_offset).__name__}."
            )
        self.reward_offset = reward_offset
        self._known: tuple[torch.Tensor, int, float] | None = None  # (buffer, version, value)

    @property
    def value(self) -> float:
        """The offset ``B`` as a float (a host read only when the buffer changed)."""
        buf = self.reward_offset.offset
        known = self._known
        if known is None or known[0] is not buf or known[1] != buf._version:
            known = (buf, buf._version, float(buf))
            self._known = known
        return known[2]

    @torch.no_grad()
    def apply(self, bonus: float) -> None:
        self.reward_offset.offset.add_(bonus)

    @torch.no_grad()
    def set(self, value: float) -> None:
        """Sets the offset to ``value`` (a start offset, a limit)."""
        buf = self.reward_offset.offset
        buf.fill_(value)
        # what fill_ stored (value rounded to float32), known without reading it back
        if buf.dtype == torch.float32:
            stored = struct.unpack("f", struct.pack("f", float(value)))[0]
            self._known = (buf, buf._version, stored)
        else:
            self._known = None

    @torch.no_grad()
    def load(self, value: torch.Tensor) -> None:
        """Sets the offset from a checkpoint's 0-d tensor."""
        self.reward_offset.offset.copy_(value)


class QTableTarget(Target):
    """Vanilla COIN: adds ``b`` to every entry of a Q-table, ``Q <- Q + b``.

    ``table`` is a tensor, or a callable returning the tensor to change in place
    (for a module whose table is a parameter or buffer, or one copy of a batched
    table: ``QTableTarget(lambda: table[i])``). :meth:`apply` also takes an
    optional ``mask`` (a bool tensor broadcastable to the table) for callers that
    add a bonus to part of a table directly; :class:`COINIteration` passes none.
    """

    def __init__(self, table: torch.Tensor | Callable[[], torch.Tensor]) -> None:
        self._table = table

    @property
    def table(self) -> torch.Tensor:
        return self._table() if callable(self._table) else self._table

    def apply(self, bonus: float | torch.Tensor, mask: torch.Tensor | None = None) -> None:
        table = self.table
        with torch.no_grad():
            if mask is None:
                table.add_(bonus)
            else:
                table.add_(torch.as_tensor(bonus, dtype=table.dtype) * mask.to(table.dtype))


class COINIteration:
    """Decides and performs COIN iterations.

    Args:
        trigger (Trigger): when.
        bonus_rule (BonusRule): how much.
        target (Target): where.

    Examples:
        >>> import torch
        >>> from torchrl_coin.coin import COINIteration, QTableTarget, ScheduleTrigger, VanillaBonus
        >>> q = torch.tensor([[0.0, 2.0], [1.0, 1.0]])
        >>> it = COINIteration(ScheduleTrigger(1), VanillaBonus(0.1), QTableTarget(q))
        >>> it.trigger.observe_episodes(torch.zeros(1))
        >>> it.step(lambda: q)
        2.1
        >>> q
        tensor([[2.1000, 4.1000],
                [3.1000, 3.1000]])
    """

    def __init__(self, trigger: Trigger, bonus_rule: BonusRule, target: Target) -> None:
        if not isinstance(trigger, Trigger):
            raise ValueError(f"COINIteration: trigger must be a Trigger, got {trigger!r}.")
        if not isinstance(bonus_rule, BonusRule):
            raise ValueError(f"COINIteration: bonus_rule must be a BonusRule, got {bonus_rule!r}.")
        if not isinstance(target, Target):
            raise ValueError(f"COINIteration: target must be a Target, got {target!r}.")
        self.trigger = trigger
        self.bonus_rule = bonus_rule
        self.target = target
        self.iterations = 0
        self.last_bonus = float("nan")
        self.skipped = 0

    def step(
        self,
        q_values: Callable[[], torch.Tensor | None] | None = None,
        value_scale: Callable[[torch.Tensor | None], float | None] | None = None,
    ) -> float | None:
        """Performs a COIN iteration if the trigger is ready; returns the bonus or ``None``.

        Args:
            q_values: callable returning the Q-values ``[N, num_actions]`` of the
                visited states ``S_eta``; called at most once, and only when the
                trigger or the rule needs it.
            value_scale: callable mapping those Q-values to the value scale that a
                relative trigger compares TD errors with; only called when such a
                trigger asks for it.

        A rule that returns ``None``, NaN, inf or a negative number (no states yet,
        NaN statistics) skips the iteration: nothing changes and the trigger is
        asked again next time.
        """
        cache: list[torch.Tensor | None] = []

        def get_q() -> torch.Tensor | None:
            if not cache:
                cache.append(q_values() if q_values is not None else None)
            return cache[0]

        def get_scale() -> float | None:
            if value_scale is None:
                raise ValueError(
                    "COINIteration: the trigger compares TD errors with the value scale, "
                    "but no value_scale was supplied."
                )
            return value_scale(get_q())

        if not self.trigger.ready(get_scale):
            return None
        bonus = self.bonus_rule(get_q() if self.bonus_rule.needs_q_values else None)
        if bonus is None or not math.isfinite(bonus) or bonus < 0:
            self.skipped += 1
            return None
        self.target.apply(bonus)
        self.iterations += 1
        self.last_bonus = float(bonus)
        self.trigger.fired()
        return float(bonus)

    def state_dict(self) -> dict[str, Any]:
        return {
            "iterations": self.iterations,
            "last_bonus": self.last_bonus,
            "skipped": self.skipped,
            "trigger": self.trigger.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.iterations = int(state_dict.get("iterations", 0))
        self.last_bonus = float(state_dict.get("last_bonus", float("nan")))
        self.skipped = int(state_dict.get("skipped", 0))
        self.trigger.load_state_dict(state_dict.get("trigger", {}))
