"""The experimental ``AbsorbingRewardOffset(terminal="capped", iteration_charge=True)``: the
start keeps the capped value's charge, every raise of the offset past the start is charged as the closed form charges it
(so an iteration's shift of the targets is the closed form's, Lemma 2)."""

import math

import pytest
import torch

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin.value_drop import iteration_value_drop, terminal_charge
from torchrl_coin.experimental import AbsorbingRewardOffset

GAMMA = 0.9


def _offset(**kw):
    return AbsorbingRewardOffset(
        0.5, terminal="capped", cap="median", ending_floor=True, gamma=GAMMA, **kw
    )


def _shift(t, offset):
    with torch.no_grad():
        t.offset.fill_(offset)
    reward, terminated = torch.tensor([0.0, 3.0]), torch.tensor([False, True])
    t.observe_rewards(reward, terminated)  # written: the floor reads the ending
    return t.shift(reward, terminated)


def test_before_the_start_is_marked_it_is_the_capped_value():
    a, b = _offset(), _offset(iteration_charge=True)
    for t in (a, b):
        _shift(t, 0.5)  # sees the ending 3: the floor is 3
    for off in (0.5, 0.75, 2.0):
        assert terminal_charge(b, off) == pytest.approx(terminal_charge(a, off))


def test_each_raise_after_the_start_shifts_targets_as_the_closed_form():
    t = _offset(iteration_charge=True)
    closed = RewardOffset(0.5, terminal="closed-form", gamma=GAMMA)
    _shift(t, 0.5)
    t.mark_charge_base()  # B_s = 0.5: charge 3 (the floor; B / (1 - gamma) = 5)
    assert terminal_charge(t, 0.5) == pytest.approx(3.0)
    prev_t, prev_c = _shift(t, 0.5), _shift(closed, 0.5)
    for off in (0.6, 0.75):
        now_t, now_c = _shift(t, off), _shift(closed, off)
        # the same change of every shifted reward, terminal or not: -b and -b / (1 - gamma)
        assert torch.allclose(now_t - prev_t, now_c - prev_c, atol=1e-5)
        prev_t, prev_c = now_t, now_c
    assert terminal_charge(t, 0.75) == pytest.approx(3.0 + 0.25 / (1 - GAMMA))
    # ... and never more than the closed form's charge
    assert terminal_charge(t, 0.75) <= 0.75 / (1 - GAMMA) + 1e-6
    # the iteration's value drop is then b / (1 - gamma) for any episode length (Lemma 2)
    rise = terminal_charge(t, 0.7) - terminal_charge(t, 0.6)
    assert iteration_value_drop(0.1, GAMMA, 4, 0.0, rise) == pytest.approx(0.1 / (1 - GAMMA))


def test_the_start_is_marked_once_and_kept_in_the_state_dict():
    t = _offset(iteration_charge=True)
    t.mark_charge_base()
    with torch.no_grad():
        t.offset.fill_(2.0)
    t.mark_charge_base()  # a later call keeps the first start
    assert float(t.charge_base) == pytest.approx(0.5)
    u = _offset(iteration_charge=True)
    u.load_state_dict(t.state_dict())
    assert float(u.charge_base) == pytest.approx(0.5)
    # a state dict from before the option: no start marked, no extra charge
    old = _offset().state_dict()
    v = _offset(iteration_charge=True)
    v.load_state_dict(old)
    assert math.isnan(float(v.charge_base))
    assert "iteration_charge=True" in repr(v)
    # loading a state without a start into a marked transform: the next mark takes the offset
    t.load_state_dict(old)
    assert math.isnan(float(t.charge_base))
    t.mark_charge_base()
    assert float(t.charge_base) == pytest.approx(0.5)  # old's offset


def test_bad_iteration_charge():
    with pytest.raises(TypeError, match="iteration_charge must be a bool"):
        AbsorbingRewardOffset(terminal="capped", gamma=GAMMA, iteration_charge=1)
    with pytest.raises(ValueError, match="use terminal='capped'"):
        AbsorbingRewardOffset(terminal="closed-form", gamma=GAMMA, iteration_charge=True)


def test_dual_coin_marks_the_offset_its_iterations_start_from():
    t = _offset(iteration_charge=True)
    coin = DualCOIN(t, None, None, gamma=GAMMA, trigger="one-shot", bonus_rule=0.5, start=0.5)
    assert math.isnan(float(t.charge_base))
    coin.step()  # no iteration (nothing observed), but iterations may begin from here
    assert float(t.charge_base) == pytest.approx(0.5)


def test_the_recipe_builds_the_iteration_charge_for_the_capped_value_only():
    from torchrl_coin.training import DQNConfig, make_env
    from torchrl_coin.training.strategies import get_strategy

    build = get_strategy("dual-coin").build
    on = DQNConfig(strategy="dual-coin", terminal="capped", terminal_iteration_charge=True)
    on.validate()
    assert build(on, make_env("CartPole-v1")).offset.iteration_charge
    closed = DQNConfig(strategy="dual-coin", terminal="closed-form", terminal_iteration_charge=True)
    assert not build(closed, make_env("CartPole-v1")).offset.iteration_charge
    assert not build(
        DQNConfig(strategy="dual-coin"), make_env("CartPole-v1")
    ).offset.iteration_charge
    with pytest.raises(ValueError, match="terminal_iteration_charge must be a bool"):
        DQNConfig(terminal_iteration_charge="yes").validate()
