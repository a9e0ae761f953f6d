"""Bonus rules: the paper's formulas, the reference's rule, constants, guards, bad statistics."""

import math

import pytest
import torch

from torchrl_coin.coin import (
    CappedBonus,
    ConstantBonus,
    DualBonus,
    ReferenceBonus,
    VanillaBonus,
    make_bonus_rule,
)

Q = torch.tensor([[1.0, 4.0, 2.0], [0.0, 0.5, 0.2], [-3.0, -1.0, -2.0]])


def test_vanilla_bonus_is_max_action_gap_plus_eps():
    # action gaps per state: 3, 0.5, 2 -> max 3
    assert VanillaBonus(0.1)(Q) == pytest.approx(3.1)


def test_dual_bonus_formula():
    gamma, horizon = 0.99, 500
    factor = (1 - gamma) / (1 - gamma**horizon)
    assert DualBonus(gamma, horizon, 0.1)(Q) == pytest.approx(factor * 3.0 + 0.1)
    # T = 1: the factor is 1 and b_dual equals the vanilla bonus
    assert DualBonus(gamma, 1, 0.1)(Q) == pytest.approx(VanillaBonus(0.1)(Q))


def test_reference_bonus_uses_global_spread():
    # max over all Q = 4, min = -3 -> 0.1 * 7 * (1 - 0.99) + 0.1
    assert ReferenceBonus(0.99, 0.1)(Q) == pytest.approx(0.1 * 7 * 0.01 + 0.1)


@pytest.mark.parametrize("rule", [VanillaBonus(0.1), DualBonus(0.9, 10), ReferenceBonus(0.9)])
@pytest.mark.parametrize(
    "q",
    [None, torch.empty(0, 3), torch.tensor([[float("nan"), 1.0]]), torch.tensor([[math.inf, 0.0]])],
)
def test_unusable_statistics_give_none(rule, q):
    assert rule(q) is None


def test_constant_and_capped():
    assert ConstantBonus(0.5)(None) == 0.5
    assert CappedBonus(VanillaBonus(0.1), 1.0)(Q) == 1.0
    assert CappedBonus(VanillaBonus(0.1), 10.0)(Q) == pytest.approx(3.1)


@pytest.mark.parametrize(
    "factory",
    [
        lambda: VanillaBonus(-0.1),
        lambda: DualBonus(1.0, 10),
        lambda: DualBonus(0.9, 0),
        lambda: ReferenceBonus(1.5),
        lambda: ConstantBonus(float("nan")),
        lambda: CappedBonus("paper", 1.0),
    ],
)
def test_bad_arguments(factory):
    with pytest.raises(ValueError):
        factory()


def test_make_bonus_rule():
    assert isinstance(make_bonus_rule("paper", gamma=0.9, horizon=10, eps_b=0.1), DualBonus)
    assert isinstance(
        make_bonus_rule("reference", gamma=0.9, horizon=None, eps_b=0.1), ReferenceBonus
    )
    assert isinstance(make_bonus_rule(0.3, gamma=0.9, horizon=None, eps_b=0.1), ConstantBonus)
    with pytest.raises(ValueError, match="horizon"):
        make_bonus_rule("paper", gamma=0.9, horizon=None, eps_b=0.1)
    with pytest.raises(ValueError, match="unknown bonus_rule"):
        make_bonus_rule("big", gamma=0.9, horizon=10, eps_b=0.1)
