"""Bonus rules: *how much* a COIN iteration adds.

A bonus rule maps the Q-values of a sample of visited states ``S_eta`` (a
``[N, num_actions]`` tensor) to the bonus ``b``. It returns ``None`` when the
statistics are unusable (no states, NaN values): the controller then skips the
iteration and the offset or table stays as it was.

* :class:`VanillaBonus`: Section 4.0.1, ``b = max_s (max_a Q - min_a Q) + eps_b``.
* :class:`DualBonus`: Section 5.1.1, ``b_dual = (1 - gamma) / (1 - gamma^T) * max_s (...) + eps_b``.
* :class:`ReferenceBonus`: the authors' code, ``b = 0.1 * (max Q - min Q) * (1 - gamma) + eps_b``
  with max and min over all Q-values.
* :class:`ConstantBonus`: a fixed ``b``.
* :class:`CappedBonus`: any rule, capped at ``max_bonus`` (a guard).
* :class:`ScaledBonus`: optimism on the task's scale, ``b = fraction * (1 - gamma) * V_scale``
  with ``V_scale`` the observed value scale (:class:`~torchrl_coin.coin.RewardScale`), so
  that each iteration lowers every value by ``fraction * V_scale``.
* :class:`StartBonus`: ``b = fraction * B0``, ``B0`` the start offset that a scaled start
  set: each iteration adds the same share of the optimism the run started with.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from torchrl_coin._numbers import check_nonnegative
from torchrl_coin.coin.scale import RewardScale

__all__ = [
    "BonusRule",
    "CappedBonus",
    "ConstantBonus",
    "DualBonus",
    "ReferenceBonus",
    "ScaledBonus",
    "StartBonus",
    "VanillaBonus",
    "make_bonus_rule",
]


def check_gamma(owner: str, gamma: Any) -> float:
    """Returns ``gamma`` as a float, or raises a ``ValueError`` unless it is in ``[0, 1)``."""
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: gamma must be a number in [0, 1), got {gamma!r}.") from None
    if not (0.0 <= g < 1.0):
        raise ValueError(f"{owner}: gamma must be in [0, 1), got {gamma!r}.")
    return g


def action_gap_max(q_values: torch.Tensor | None) -> float | None:
    """``max_s (max_a Q(s, a) - min_a Q(s, a))`` over the rows of ``q_values``; ``None`` if unusable."""
    if q_values is None or q_values.numel() == 0:
        return None
    q = q_values.detach().reshape(-1, q_values.shape[-1]).double()
    gap = float((q.max(-1).values - q.min(-1).values).max())
    return gap if math.isfinite(gap) else None


class BonusRule:
    """Base class: ``rule(q_values) -> float | None``."""

    #: whether the rule reads Q-values (a constant bonus does not)
    needs_q_values: bool = True

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        raise NotImplementedError

    def bind(self, gamma: float, scale: RewardScale) -> None:
        """Gives a rule built without them the controller's discount and scale tracker
        (:class:`~torchrl_coin.DualCOIN` calls it); a no-op for rules that read neither."""


class VanillaBonus(BonusRule):
    """``b = max_{s in S_eta} (max_a Q(s, a) - min_a Q(s, a)) + eps_b`` (Section 4.0.1).

    Examples:
        >>> import torch
        >>> VanillaBonus(eps_b=0.1)(torch.tensor([[1.0, 3.0], [0.0, 0.5]]))
        2.1
    """

    def __init__(self, eps_b: float = 0.1) -> None:
        self.eps_b = check_nonnegative("VanillaBonus", "eps_b", eps_b)

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        gap = action_gap_max(q_values)
        return None if gap is None else gap + self.eps_b


class DualBonus(BonusRule):
    """``b_dual = (1 - gamma) / (1 - gamma^T) * max_s (max_a Q - min_a Q) + eps_b`` (Section 5.1.1).

    Args:
        gamma (float): discount factor in ``[0, 1)``.
        horizon (int): the horizon ``T`` (episode time limit), at least 1.
        eps_b (float, optional): Defaults to ``0.1``.

    Examples:
        >>> import torch
        >>> rule = DualBonus(gamma=0.5, horizon=2, eps_b=0.1)
        >>> rule(torch.tensor([[0.0, 3.0]]))  # (0.5 / 0.75) * 3 + 0.1
        2.1
    """

    def __init__(self, gamma: float, horizon: int, eps_b: float = 0.1) -> None:
        self.gamma = check_gamma("DualBonus", gamma)
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"DualBonus: horizon must be an integer >= 1, got {horizon!r}.")
        self.horizon = horizon
        self.eps_b = check_nonnegative("DualBonus", "eps_b", eps_b)

    @property
    def factor(self) -> float:
        """``(1 - gamma) / (1 - gamma^T)``."""
        return (1.0 - self.gamma) / (1.0 - self.gamma**self.horizon)

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        gap = action_gap_max(q_values)
        return None if gap is None else self.factor * gap + self.eps_b


class ReferenceBonus(BonusRule):
    """The authors' code: ``b = scale * (max Q - min Q) * (1 - gamma) + eps_b``.

    ``max Q`` and ``min Q`` run over *all* Q-values given (every state, every
    action), not per state. ``scale`` is ``0.1`` there.

    Examples:
        >>> import torch
        >>> b = ReferenceBonus(gamma=0.9, eps_b=0.1)(torch.tensor([[1.0, 3.0], [-7.0, 0.0]]))
        >>> round(b, 6)  # 0.1 * (3 - (-7)) * 0.1 + 0.1
        0.2
    """

    def __init__(self, gamma: float, eps_b: float = 0.1, scale: float = 0.1) -> None:
        self.gamma = check_gamma("ReferenceBonus", gamma)
        self.eps_b = check_nonnegative("ReferenceBonus", "eps_b", eps_b)
        self.scale = check_nonnegative("ReferenceBonus", "scale", scale)

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        if q_values is None or q_values.numel() == 0:
            return None
        q = q_values.detach().double()
        spread = float(q.max() - q.min())
        if not math.isfinite(spread):
            return None
        return self.scale * spread * (1.0 - self.gamma) + self.eps_b


class ConstantBonus(BonusRule):
    """A fixed bonus ``b``.

    Examples:
        >>> ConstantBonus(0.5)(None)
        0.5
    """

    needs_q_values = False

    def __init__(self, value: float) -> None:
        self.value = check_nonnegative("ConstantBonus", "value", value)

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        return self.value


class CappedBonus(BonusRule):
    """Caps another rule at ``max_bonus`` (a guard against a runaway offset).

    Examples:
        >>> import torch
        >>> CappedBonus(VanillaBonus(0.1), max_bonus=1.0)(torch.tensor([[0.0, 5.0]]))
        1.0
    """

    def __init__(self, rule: BonusRule, max_bonus: float) -> None:
        if not isinstance(rule, BonusRule):
            raise ValueError(f"CappedBonus: rule must be a BonusRule, got {rule!r}.")
        self.rule = rule
        self.max_bonus = check_nonnegative("CappedBonus", "max_bonus", max_bonus)
        self.needs_q_values = rule.needs_q_values

    def bind(self, gamma: float, scale: RewardScale) -> None:
        self.rule.bind(gamma, scale)

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        b = self.rule(q_values)
        return None if b is None else min(b, self.max_bonus)


class ScaledBonus(BonusRule):
    """Optimism sized by the task: ``b = fraction * (1 - gamma) * V_scale``.

    By Lemma 2 a bonus ``b`` lowers every value by ``b / (1 - gamma)``; this rule makes
    that drop a set ``fraction`` of the value scale observed so far
    (:meth:`RewardScale.value_scale`: ``V_max = max |r| / (1 - gamma)``, so ``b = fraction *
    max |r|``; or with ``basis="return"`` the tighter ``min(max |G|, V_max)``). Rescaling
    every reward by ``c`` rescales the bonus by ``c``: the same ``fraction`` means the
    same optimism on MiniGrid (returns at most 1) and on LunarLander (hundreds), which
    an absolute ``eps_b`` cannot. Skips the iteration (returns ``None``) while no
    non-zero reward has been seen.

    Args:
        gamma (float, optional): discount factor of the loss, in ``[0, 1)``; ``None``
            (default): the controller's.
        scale (RewardScale, optional): the tracker that the controller feeds; ``None``
            (default): the controller's own.

    Keyword Args:
        fraction (float, optional): the value drop per iteration, in units of
            ``V_scale``. Defaults to ``0.5``.
        basis (str, optional): ``"reward"`` or ``"return"`` (see above). Defaults to
            ``"reward"``.

    Examples:
        >>> import torch
        >>> from torchrl_coin.coin import RewardScale, ScaledBonus
        >>> scale = RewardScale()
        >>> rule = ScaledBonus(0.9, scale, fraction=0.5)
        >>> rule(None) is None  # nothing observed
        True
        >>> scale.observe(rewards=torch.tensor([2.0]), returns=torch.tensor([4.0]))
        >>> round(rule(None), 6)  # 0.5 * (1 - 0.9) * 2 / (1 - 0.9): half the largest reward
        1.0
        >>> round(ScaledBonus(0.9, scale, basis="return")(None), 6)  # 0.5 * 0.1 * min(4, 20)
        0.2
    """

    needs_q_values = False

    def __init__(
        self,
        gamma: float | None = None,
        scale: RewardScale | None = None,
        *,
        fraction: float = 0.5,
        basis: str = "reward",
    ) -> None:
        self.gamma = None if gamma is None else check_gamma("ScaledBonus", gamma)
        if scale is not None and not isinstance(scale, RewardScale):
            raise ValueError(f"ScaledBonus: scale must be a RewardScale, got {scale!r}.")
        self.scale = scale
        self.fraction = check_nonnegative("ScaledBonus", "fraction", fraction)
        RewardScale().value_scale(0.0, basis)  # checks the basis
        self.basis = basis

    def bind(self, gamma: float, scale: RewardScale) -> None:
        if self.gamma is None:
            self.gamma = gamma
        if self.scale is None:
            self.scale = scale

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        if self.scale is None or self.gamma is None:
            raise ValueError(
                "ScaledBonus: no scale tracker (a RewardScale); give it to DualCOIN(bonus_rule=...), which "
                "binds its own, or build it with ScaledBonus(gamma, scale)."
            )
        v = self.scale.value_scale(self.gamma, self.basis)
        if v <= 0.0:
            return None
        return self.fraction * (1.0 - self.gamma) * v


class StartBonus(BonusRule):
    """A bonus in units of the start offset: ``b = fraction * B0``.

    ``B0`` is the offset that :class:`~torchrl_coin.DualCOIN`'s scaled start set
    (``RewardScale.start_offset_value``; the initial offset where the scaled start left
    it), so each iteration lowers every value by ``fraction * B0 / (1 - gamma)``, the
    same share of the optimism the run began with. With a start on the median per-step
    reward (``ScaledStart(basis="median")``) the bonus is then on the per-step scale of the
    task, not on the scale of its rarest or largest reward (LunarLander's landing and
    crash rewards of 100 against per-step rewards of a few units). Skips the iteration
    (returns ``None``) while no start offset is set.

    Args:
        scale (RewardScale, optional): the tracker that the controller feeds; ``None``
            (default): the controller's own.

    Keyword Args:
        fraction (float, optional): the bonus in units of ``B0``. Defaults to ``0.5``.

    Examples:
        >>> from torchrl_coin.coin import RewardScale, StartBonus
        >>> scale = RewardScale()
        >>> rule = StartBonus(scale, fraction=0.5)
        >>> rule(None) is None  # no start offset yet
        True
        >>> scale.start_offset_value = 1.0  # CartPole: the median step pays 1
        >>> rule(None)
        0.5
    """

    needs_q_values = False

    def __init__(self, scale: RewardScale | None = None, *, fraction: float = 0.5) -> None:
        if scale is not None and not isinstance(scale, RewardScale):
            raise ValueError(f"StartBonus: scale must be a RewardScale, got {scale!r}.")
        self.scale = scale
        self.fraction = check_nonnegative("StartBonus", "fraction", fraction)

    def bind(self, gamma: float, scale: RewardScale) -> None:
        if self.scale is None:
            self.scale = scale

    def __call__(self, q_values: torch.Tensor | None) -> float | None:
        if self.scale is None:
            raise ValueError(
                "StartBonus: no scale tracker (a RewardScale); give it to DualCOIN(bonus_rule=...), which "
                "binds its own, or build it with StartBonus(scale)."
            )
        b0 = self.scale.start_offset_value
        if not (b0 > 0.0 and math.isfinite(b0)):
            return None
        return self.fraction * b0


def make_bonus_rule(
    rule: str | float | BonusRule,
    *,
    gamma: float,
    horizon: int | None = None,
    eps_b: float = 0.1,
    scale: RewardScale | None = None,
    fraction: float = 0.5,
    basis: str = "reward",
) -> BonusRule:
    """Builds a bonus rule from a name, a number (constant bonus) or returns the object given.

    Names: ``"paper"`` (:class:`DualBonus`; needs ``horizon``), ``"reference"``
    (:class:`ReferenceBonus`), ``"vanilla"`` (:class:`VanillaBonus`), ``"scaled"``
    (:class:`ScaledBonus` with ``fraction`` and ``basis``), ``"start"``
    (:class:`StartBonus` with ``fraction``). Without ``scale`` the last two take the
    controller's tracker when given to :class:`~torchrl_coin.DualCOIN`.

    Examples:
        >>> rule = make_bonus_rule("paper", gamma=0.99, horizon=500, eps_b=0.1)
        >>> type(rule).__name__, rule.horizon
        ('DualBonus', 500)
        >>> make_bonus_rule(0.5, gamma=0.99).value
        0.5
    """
    if isinstance(rule, BonusRule):
        return rule
    if isinstance(rule, (int, float)) and not isinstance(rule, bool):
        return ConstantBonus(rule)
    if rule == "paper":
        if horizon is None:
            raise ValueError(
                "bonus_rule='paper' needs the horizon T (the episode time limit): pass "
                "make_bonus_rule('paper', gamma=..., horizon=T), DualBonus(gamma, horizon=T), "
                "or use DualCOIN.paper(loss, buffer, horizon=T)."
            )
        return DualBonus(gamma, horizon, eps_b)
    if rule == "reference":
        return ReferenceBonus(gamma, eps_b)
    if rule == "vanilla":
        return VanillaBonus(eps_b)
    if rule == "scaled":
        return ScaledBonus(gamma, scale, fraction=fraction, basis=basis)
    if rule == "start":
        return StartBonus(scale, fraction=fraction)
    raise ValueError(
        f"unknown bonus_rule {rule!r}: use 'paper', 'reference', 'vanilla', 'scaled', "
        "'start', a number (constant bonus) or a BonusRule object."
    )
