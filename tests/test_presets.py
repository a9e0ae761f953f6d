"""DualCOIN's presets: the paper's dual-COIN and the reference code's behaviour, built from a
loss as ``from_loss`` builds the recommended configuration."""

from __future__ import annotations

import pytest
import torch
from _offset_batches import dqn_loss
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import (
    DispersionTrigger,
    DualBonus,
    OneShotTrigger,
    ReferenceBonus,
)

GAMMA = 0.9


def episodes(returns: list[float]) -> TensorDict:
    """A collected batch of transitions in each of which an episode with that return ends."""
    n = len(returns)
    done = torch.ones(n, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.randn(n, 3),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,)), 2),
            "next": {
                "observation": torch.randn(n, 3),
                "reward": torch.ones(n, 1),
                "done": done,
                "terminated": done.clone(),
                "episode_reward": torch.tensor(returns).reshape(n, 1),
            },
        },
        batch_size=[n],
    )


def parts():
    loss = dqn_loss(GAMMA)
    rb = ReplayBuffer(
        storage=LazyTensorStorage(100), transform=RewardOffset(terminal="plain"), batch_size=4
    )
    rb.extend(episodes([0.0] * 20))
    return loss, rb


def gap_bound(loss, rb) -> float:
    """``max_s (max_a Q - min_a Q)`` and ``max Q - min Q`` over every stored state."""
    with torch.no_grad():
        q = loss.value_network(rb[:].select("observation"))["action_value"]
    return float((q.max(-1).values - q.min(-1).values).max()), float(q.max() - q.min())


def run(coin: DualCOIN, rounds: int) -> list[float | None]:
    """``rounds`` batches of ten equal returns (stable: the dispersion triggers fire)."""
    out = []
    for _ in range(rounds):
        coin.observe(episodes([5.0] * 10))
        out.append(coin.step())
    return out


def test_paper_preset_settings_and_a_run():
    loss, rb = parts()
    coin = DualCOIN.paper(loss, rb, horizon=50)
    assert coin.gamma == GAMMA and coin.value_network is loss.value_network
    assert coin.reward_offset is rb.transform[0]
    assert isinstance(coin.trigger, DispersionTrigger)
    assert (coin.trigger.threshold, coin.trigger.window, coin.trigger.min_episodes_between) == (
        0.05,
        10,
        10,
    )
    assert isinstance(coin.bonus_rule, DualBonus) and coin.bonus_rule.horizon == 50
    assert coin.start is None  # no scaled start
    assert coin.offset == pytest.approx(0.1)  # starts at eps_b, no scaled start
    bonuses = run(coin, 3)
    assert all(b is not None for b in bonuses)  # continual: every ten stable episodes
    gap, _ = gap_bound(loss, rb)
    factor = (1 - GAMMA) / (1 - GAMMA**50)
    for b in bonuses:
        assert 0.1 <= b <= factor * gap + 0.1 + 1e-6
    assert coin.iterations == 3
    assert coin.offset == pytest.approx(0.1 + sum(bonuses))


def test_reference_preset_settings_and_a_run():
    loss, rb = parts()
    coin = DualCOIN.reference(loss, rb)
    assert coin.gamma == GAMMA and coin.value_network is loss.value_network
    assert isinstance(coin.trigger, OneShotTrigger)
    assert isinstance(coin.trigger.trigger, DispersionTrigger)
    assert isinstance(coin.bonus_rule, ReferenceBonus)
    assert coin.start is None  # no scaled start
    assert coin.offset == pytest.approx(0.1)
    bonuses = run(coin, 3)
    assert bonuses[0] is not None and bonuses[1:] == [None, None]  # at most one iteration
    _, spread = gap_bound(loss, rb)
    assert 0.1 <= bonuses[0] <= 0.1 * spread * (1 - GAMMA) + 0.1 + 1e-6
    assert coin.iterations == 1
    assert coin.offset == pytest.approx(0.1 + bonuses[0])


def test_presets_take_overrides():
    loss, rb = parts()
    coin = DualCOIN.paper(loss, rb, horizon=50, eps_b=0.2, trigger=DispersionTrigger(window=5))
    assert coin.bonus_rule.eps_b == 0.2 and coin.offset == pytest.approx(0.2)
    assert coin.trigger.window == 5
    loss, rb = parts()
    coin = DualCOIN.reference(loss, rb, bonus_rule=0.5)
    assert coin.bonus_rule.value == 0.5 and isinstance(coin.trigger, OneShotTrigger)


def test_paper_preset_needs_the_horizon():
    loss, rb = parts()
    with pytest.raises(TypeError, match="horizon"):
        DualCOIN.paper(loss, rb)


def test_presets_read_gamma_from_the_loss():
    loss, rb = parts()
    with pytest.raises(ValueError, match="differs from the loss's"):
        DualCOIN.reference(loss, rb, gamma=0.5)
