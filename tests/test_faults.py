"""Faults and bad input: never-ending episodes, vector rewards, devices, random inputs."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict import TensorDict

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import DispersionTrigger, ScheduleTrigger


def batch(n=4, done=False, ret=1.0, reward_dim=1):
    d = torch.full((n, 1), done)
    return TensorDict(
        {
            "next": {
                "reward": torch.ones(n, reward_dim),
                "done": d,
                "terminated": d.clone(),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
                "episode_reward": torch.full((n, reward_dim), ret),
            }
        },
        batch_size=[n],
    )


def test_episode_that_never_ends_counts_frames_and_never_fires():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.99,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )
    for _ in range(50):
        coin.observe(batch(done=False))
        assert coin.step() is None
    assert coin.frames == 200 and coin.episodes == 0 and coin.iterations == 0
    # no return yet: no dispersion to report (metrics holds finite values only)
    m = coin.metrics()
    assert "coin/dispersion" not in m and all(math.isfinite(v) for v in m.values())


def test_vector_rewards_are_rejected_with_a_clear_message():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.99,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )
    with pytest.raises(ValueError, match="scalar per step"):
        coin.observe(batch(done=True, reward_dim=2))
    assert coin.frames == 0


def test_reward_offset_shifts_vector_rewards_componentwise():
    td = batch(reward_dim=3)
    out = RewardOffset(0.5, terminal="plain")(td)["next", "reward"]
    assert torch.equal(out, torch.full((4, 3), 0.5))


def test_offset_follows_the_batch_device():
    t = RewardOffset(0.25, terminal="plain")
    reward = torch.ones(3, 1, device="meta")
    out = t.shift(reward)
    assert out.device.type == "meta" and t.offset.device.type == "cpu"


def test_infinite_reward_is_rejected_before_any_state_change():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.99,
        bonus_rule=0.5,
        trigger=ScheduleTrigger(1),
        start=None,
    )
    bad = batch(done=True)
    bad["next", "reward"][2] = float("inf")
    before = coin.state_dict()
    coin.observe(bad)  # checked at the next fold: here the step, whose trigger counts episodes
    with pytest.raises(ValueError, match="frame 2"):
        coin.step()
    assert coin.offset == pytest.approx(0.1) and coin.trigger.count == 0
    coin.load_state_dict(before)  # drops the pending batch
    assert coin.step() is None and coin.offset == pytest.approx(0.1)


def test_non_finite_episode_return_is_skipped_with_a_warning():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.99,
        bonus_rule=0.5,
        trigger=DispersionTrigger(window=2, min_episodes_between=2),
        start=None,
    )
    b = batch(done=True)
    b["next", "episode_reward"][0] = float("nan")
    coin.observe(b)
    with pytest.warns(UserWarning, match="non-finite"):
        assert coin.episodes == 3  # the returns are checked where they are folded
    assert all(math.isfinite(x) for x in coin.trigger._returns)


floats = st.floats(-1e3, 1e3, allow_nan=False, width=32)


@settings(max_examples=80, deadline=None)
@given(
    rewards=st.lists(floats, min_size=1, max_size=20),
    terminated=st.lists(st.booleans(), min_size=20, max_size=20),
    offset=st.floats(0, 100, width=32),
    gamma=st.floats(0, 0.999),
    correction=st.booleans(),
)
def test_reward_offset_property(rewards, terminated, offset, gamma, correction):
    n = len(rewards)
    r = torch.tensor(rewards, dtype=torch.float64).unsqueeze(-1)
    term = torch.tensor(terminated[:n]).unsqueeze(-1)
    td = TensorDict({"next": {"reward": r.clone(), "terminated": term}}, batch_size=[n])
    t = RewardOffset(offset, terminal="closed-form" if correction else "plain", gamma=gamma)
    out = t(td)["next", "reward"]
    b = float(t.offset)  # the float32 buffer's value
    extra = gamma * b / (1 - gamma) if correction else 0.0
    expected = r - b - term.double() * extra
    torch.testing.assert_close(out, expected, rtol=1e-6, atol=1e-6)
    # the shift never depends on the reward itself: shifting then adding back recovers it
    torch.testing.assert_close(out + b + term.double() * extra, r, rtol=1e-6, atol=1e-4)
