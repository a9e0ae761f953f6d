"""The capped value's ending floor: ``RewardOffset(terminal="capped", ending_floor=True, cap="largest")``.

``V_T = -min(B / (1 - gamma), max(min(B, c) / (1 - gamma), m))``, ``m`` the largest terminal
reward seen (at least 0). On a task whose steps pay nothing (the paper's bridge) the capped
value is the plain offset, under which the first goal found (+10) is worth ``r_T - B``,
above an unvisited state's start; the floor charges it down to that start.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_coin import RewardOffset
from torchrl_coin.training import DQNConfig

GAMMA = 0.99


def _shift(t: RewardOffset, rewards, terminated) -> torch.Tensor:
    n = len(rewards)
    batch = TensorDict(
        {
            "next": {
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(n, 1),
                "terminated": torch.tensor(terminated).reshape(n, 1),
            }
        },
        batch_size=[n],
    )
    t.inv(batch)  # written to the buffer: the floor reads the endings there
    return t(batch)["next", "reward"].reshape(-1)


def _floor(offset: float = 0.5, **kwargs) -> RewardOffset:
    return RewardOffset(offset, terminal="capped", gamma=GAMMA, ending_floor=True, **kwargs)


def test_bridge_goals_are_charged_the_largest_ending_found():
    """Steps pay 0 (c = 0): without the floor a goal is worth r_T - B; with it the
    absorbing state costs m, the largest terminal reward so far, once it has been seen."""
    plain_cap = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    floored = _floor()
    # falls only: m stays 0, the capped value is the plain offset
    assert _shift(floored, [0.0, -10.0], [False, True]).tolist() == pytest.approx([-0.5, -10.5])
    assert float(floored.ending_reward_max) == 0.0
    # the +10 goal is found: it is charged 10, so it is worth about an unvisited state's 0
    got = _shift(floored, [0.0, 10.0], [False, True])
    assert got.tolist() == pytest.approx([-0.5, 10.0 - 0.5 - GAMMA * 10.0])
    assert _shift(plain_cap, [10.0], [True]).item() == pytest.approx(9.5)  # above 0
    # then +30: every ending is charged 30, so their order (and gaps) stay
    got = _shift(floored, [10.0, 30.0, -10.0], [True, True, True])
    want = [r - 0.5 - GAMMA * 30.0 for r in (10.0, 30.0, -10.0)]
    assert got.tolist() == pytest.approx(want, abs=1e-5)
    assert float(floored.ending_reward_max) == 30.0
    assert float(floored.terminal_value()) == pytest.approx(-30.0)


def test_the_charge_is_never_above_the_closed_form_and_never_below_the_cap():
    small = _floor(0.1)  # B / (1 - gamma) = 10 < m = 30: the closed form bounds it
    _shift(small, [30.0], [True])
    assert float(small.terminal_value()) == pytest.approx(-0.1 / (1 - GAMMA))
    pole = _floor(0.5)  # c = 1 >= B: the closed form, m = 1 below it changes nothing
    _shift(pole, [1.0, 1.0, 1.0], [False, False, True])
    closed = RewardOffset(0.5, terminal="closed-form", gamma=GAMMA)
    fall = _shift(pole, [1.0], [True]).item()
    assert fall == pytest.approx(_shift(closed, [1.0], [True]).item())
    # the charge moves with B: lowering B below the floor lowers it to the closed form
    floored = _floor(0.5)
    _shift(floored, [30.0], [True])
    floored.offset.fill_(0.2)
    assert float(floored.terminal_value()) == pytest.approx(-0.2 / (1 - GAMMA))


def test_only_finite_terminal_rewards_raise_the_floor():
    t = _floor()
    _shift(t, [50.0, float("nan"), 3.0], [False, True, True])
    assert float(t.ending_reward_max) == 3.0  # the non-terminal 50 and the NaN are not read
    # an n-step ending counts as its discounted sum
    batch = TensorDict(
        {
            "next": {"reward": torch.tensor([[7.0]]), "terminated": torch.tensor([[True]])},
            "steps_to_next_obs": torch.tensor([[3]]),
        },
        batch_size=[1],
    )
    t.inv(batch)
    assert float(t.ending_reward_max) == 7.0


def test_state_dict_round_trip_and_state_dicts_from_before_the_floor():
    t = _floor()
    _shift(t, [12.0], [True])
    restored = _floor(0.0)
    restored.load_state_dict(t.state_dict())
    assert float(restored.ending_reward_max) == 12.0 and float(restored.offset) == 0.5
    old = RewardOffset(
        0.5, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False
    ).state_dict()  # no floor entry
    fresh = _floor(0.0)
    fresh.load_state_dict(old)
    assert float(fresh.ending_reward_max) == 0.0 and float(fresh.offset) == 0.5
    # a transform without the floor keeps its state dict as before
    assert "ending_reward_max" not in old
    assert "ending_floor=True" in repr(t)


def test_bad_arguments_say_what_to_fix():
    with pytest.raises(ValueError, match="terminal='capped'"):
        RewardOffset(0.5, terminal="closed-form", gamma=GAMMA, ending_floor=True)
    with pytest.raises(TypeError, match="bool"):
        RewardOffset(0.5, terminal="capped", gamma=GAMMA, ending_floor="yes", cap="largest")
    with pytest.raises(ValueError, match="bool"):
        DQNConfig(terminal="capped", terminal_ending_floor=1).validate()


def test_the_recipe_builds_the_floor():
    from torchrl_coin.training import make_env
    from torchrl_coin.training.strategies import get_strategy

    config = DQNConfig(
        strategy="dual-coin", terminal="capped", terminal_cap="median", terminal_ending_floor=True
    )
    config.validate()
    parts = get_strategy("dual-coin").build(config, make_env("CartPole-v1"))
    assert parts.offset.ending_floor and parts.offset.cap == "median"
    # the floor belongs to the capped value: the recipe's other terminal modes go without it
    closed = DQNConfig(strategy="dual-coin", terminal="closed-form")
    assert not get_strategy("dual-coin").build(closed, make_env("CartPole-v1")).offset.ending_floor
