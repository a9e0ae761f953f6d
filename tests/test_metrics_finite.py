"""DualCOIN.metrics(): every value a logger receives is a finite float, at every stage."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import QValueActor

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import ScheduleTrigger, TDErrorTrigger


def episodes(returns):
    """A collected batch in which one episode per entry of ``returns`` ends."""
    n = len(returns)
    done = torch.ones(n, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.randn(n, 2),
            "action": torch.nn.functional.one_hot(torch.randint(3, (n,)), 3),
            "next": {
                "observation": torch.randn(n, 2),
                "reward": torch.ones(n, 1),
                "done": done,
                "terminated": done.clone(),
                "episode_reward": torch.tensor(returns, dtype=torch.float32).reshape(n, 1),
            },
        },
        batch_size=[n],
    )


def make_coin(trigger):
    qnet = QValueActor(torch.nn.Linear(2, 3), in_keys=["observation"], spec=OneHot(3))
    rb = ReplayBuffer(storage=LazyTensorStorage(64), batch_size=4)
    rb.extend(episodes([0.0] * 8))
    return DualCOIN(
        RewardOffset(terminal="plain"),
        qnet,
        rb,
        gamma=0.9,
        trigger=trigger,
        num_states=8,
        bonus_rule="reference",
        start=None,
    )


def assert_finite(coin, stage):
    bad = {k: v for k, v in coin.metrics().items() if not math.isfinite(v)}
    assert not bad, f"non-finite metrics {stage}: {bad}"


@pytest.mark.parametrize(
    "trigger, fires",
    [("one-shot", True), (ScheduleTrigger(1), True), (TDErrorTrigger(0.1), False)],
    ids=["one-shot", "schedule", "td-error"],
)
def test_metrics_are_finite_before_and_after_an_iteration(trigger, fires):
    coin = make_coin(trigger)
    assert_finite(coin, "before any episode")
    coin.observe(episodes([1.0]))  # a single return: no dispersion yet
    assert_finite(coin, "after one episode")
    coin.observe(episodes([1.0] * 12))
    coin.step()
    if fires:
        assert coin.iterations >= 1
        assert coin.metrics()["coin/last_bonus"] == pytest.approx(coin.history[-1][1])
    assert_finite(coin, f"after {coin.iterations} iteration(s)")
