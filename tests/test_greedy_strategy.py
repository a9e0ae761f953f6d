"""The ``greedy`` strategy: greedy acting on the Q-network, no reward offset, no exploration."""

from __future__ import annotations

import pytest

import torchrl_coin.training.strategies as strategies
from torchrl_coin.training import STRATEGIES, DQNConfig, train_dqn

TINY = dict(total_steps=300, learning_starts=100, hidden=(16,), seed=0)


def test_greedy_is_a_strategy():
    assert "greedy" in STRATEGIES
    DQNConfig(strategy="greedy").validate()


def test_greedy_builds_no_offset_no_normalisation_no_exploration(monkeypatch):
    built = []

    def forbid(name):
        def make(*args, **kwargs):
            built.append(name)
            raise AssertionError(f"greedy built a {name}")

        return make

    for name in (
        "RewardOffset",
        "OptimisticRewardNormalization",
        "EGreedyModule",
        "BoltzmannModule",
    ):
        monkeypatch.setattr(strategies, name, forbid(name))
    res = train_dqn(DQNConfig(strategy="greedy", **TINY))
    assert built == []
    assert res.iterations == 0 and res.final_offset == 0.0
    # with epsilon-greedy the same patch fails: the check sees the exploration module
    with pytest.raises(AssertionError, match="EGreedyModule"):
        train_dqn(DQNConfig(strategy="egreedy", **TINY))
