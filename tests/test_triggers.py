"""Triggers on crafted inputs: dispersion, TD error, schedule, one-shot, combinations."""

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from torchrl_coin.coin import (
    AllOf,
    AnyOf,
    DispersionTrigger,
    OneShotTrigger,
    ScheduleTrigger,
    TDErrorTrigger,
    make_trigger,
)


def feed(trigger, returns):
    """Feeds returns one episode at a time; returns the indices at which it fired."""
    fired = []
    for i, r in enumerate(returns):
        trigger.observe_episodes(torch.tensor([float(r)]))
        if trigger.ready():
            fired.append(i)
            trigger.fired()
    return fired


def test_constant_returns_fire_every_min_episodes():
    assert feed(DispersionTrigger(0.05, 10, 10), [200.0] * 35) == [9, 19, 29]


def test_noisy_returns_never_fire():
    torch.manual_seed(0)
    # returns around 100 +- 20 have dispersion ~0.2, far above 0.05
    returns = (100 + 20 * torch.randn(200)).tolist()
    assert feed(DispersionTrigger(0.05, 10, 10), returns) == []


def test_all_zero_sparse_returns_fire():
    # std 0 / (|0| + 1e-5) = 0: a stuck agent with zero returns looks "stable"
    assert feed(DispersionTrigger(0.05, 10, 10), [0.0] * 20) == [9, 19]


def test_negative_returns_use_absolute_mean():
    assert feed(DispersionTrigger(0.05, 10, 10), [-200.0] * 10) == [9]
    noisy = [-100.0 + (30.0 if i % 2 else -30.0) for i in range(30)]
    assert feed(DispersionTrigger(0.05, 10, 10), noisy) == []


def test_min_episodes_between_and_window_are_separate():
    t = DispersionTrigger(0.05, window=4, min_episodes_between=6)
    assert feed(t, [5.0] * 13) == [5, 11]


def test_several_episodes_in_one_batch():
    t = DispersionTrigger(0.05, window=3, min_episodes_between=3)
    t.observe_episodes(torch.tensor([10.0, 10.0]))
    assert not t.ready()
    t.observe_episodes(torch.tensor([[10.0], [10.0]]))
    assert t.ready()
    assert t.episodes_since == 4


def test_dispersion_value_matches_formula():
    t = DispersionTrigger(0.05, window=3, min_episodes_between=0)
    t.observe_episodes(torch.tensor([1.0, 2.0, 3.0]))
    x = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    assert t.dispersion == pytest.approx(float(x.std(unbiased=False) / (x.mean().abs() + 1e-5)))


@pytest.mark.parametrize(
    "kwargs",
    [dict(window=1), dict(threshold=-0.1), dict(min_episodes_between=-1), dict(window=2.5)],
)
def test_dispersion_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        DispersionTrigger(**kwargs)


def test_td_error_trigger_absolute_max():
    t = TDErrorTrigger(0.1, window=2, reduction="max", relative=False)
    t.observe_td_errors(torch.tensor([0.5]))
    t.observe_td_errors(torch.tensor([0.05]))
    assert not t.ready()  # the window still holds 0.5
    t.observe_td_errors(torch.tensor([0.05, -0.09]))
    assert t.ready()
    t.fired()
    assert not t.ready()  # needs a fresh window after an iteration


def test_td_error_trigger_relative_to_value_scale():
    t = TDErrorTrigger(0.01, window=3, reduction="mean", relative=True)
    for _ in range(3):
        t.observe_td_errors(torch.full((32,), 0.5))
    assert not t.ready(lambda: 10.0)  # 0.5 / 10 = 0.05 > 0.01
    assert t.ready(lambda: 100.0)  # 0.5 / 100 = 0.005 < 0.01
    assert not t.ready(lambda: None)  # no scale: never fires
    assert not t.ready(None)


def test_td_error_trigger_ignores_nan_and_empty():
    t = TDErrorTrigger(0.1, window=1, relative=False)
    t.observe_td_errors(torch.tensor([float("nan")]))
    t.observe_td_errors(torch.tensor([]))
    assert not t.ready()


def test_schedule_trigger_steps_and_episodes():
    t = ScheduleTrigger(100, unit="steps")
    t.observe_steps(99)
    t.observe_episodes(torch.zeros(50))
    assert not t.ready()
    t.observe_steps(1)
    assert t.ready()
    t.fired()
    assert not t.ready()
    with pytest.raises(ValueError, match="unit"):
        ScheduleTrigger(3, unit="hours")


def test_one_shot_fires_once():
    assert feed(OneShotTrigger(DispersionTrigger(0.05, 10, 10)), [1.0] * 50) == [9]


def test_all_of_and_any_of():
    both = AllOf(ScheduleTrigger(20), DispersionTrigger(0.05, 10, 10))
    assert feed(both, [1.0] * 45) == [19, 39]
    either = AnyOf(ScheduleTrigger(15), DispersionTrigger(0.05, 10, 10))
    noisy = [1.0 if i % 2 else 3.0 for i in range(31)]
    assert feed(either, noisy) == [14, 29]
    with pytest.raises(ValueError):
        AllOf()


def test_state_dict_round_trip_continues_identically():
    a = DispersionTrigger(0.05, 10, 10)
    feed(a, [5.0] * 14)
    b = DispersionTrigger(0.05, 10, 10)
    b.load_state_dict(a.state_dict())
    tail = [5.0] * 30
    assert feed(a, tail) == feed(b, tail)


def test_make_trigger():
    assert isinstance(make_trigger("dispersion"), DispersionTrigger)
    assert isinstance(make_trigger("one-shot"), OneShotTrigger)
    with pytest.raises(ValueError, match="unknown trigger"):
        make_trigger("sometimes")


@settings(max_examples=60, deadline=None)
@given(
    returns=st.lists(st.floats(-1e4, 1e4, allow_nan=False), min_size=0, max_size=60),
    threshold=st.floats(0.0, 1.0),
)
def test_dispersion_property(returns, threshold):
    """Fires only with a full window, enough episodes since the last firing and low dispersion."""
    t = DispersionTrigger(threshold, window=5, min_episodes_between=5)
    last = -1
    for i, r in enumerate(returns):
        t.observe_episodes(torch.tensor([r]))
        if t.ready():
            # the returns as the trigger holds them (float32, as episode returns arrive),
            # its dispersion computed in float64
            window = torch.tensor(returns[max(0, i - 4) : i + 1], dtype=torch.float32).double()
            assert i >= 4 and i - last >= 5
            d = window.std(unbiased=False) / (window.mean().abs() + 1e-5)
            assert float(d) < threshold
            last = i
            t.fired()


def test_dispersion_is_recomputed_whenever_the_window_changes():
    t = DispersionTrigger(threshold=0.05, window=3, min_episodes_between=0)
    t.observe_episodes(torch.tensor([10.0, 10.0, 10.0]))
    assert t.dispersion == 0.0 and t.ready()
    t.observe_episodes(torch.tensor([40.0]))  # window [10, 10, 40]
    expected = float(torch.tensor([10.0, 10.0, 40.0]).double().std(unbiased=False) / 20.00001)
    assert t.dispersion == pytest.approx(expected) and not t.ready()
    t.observe_episodes(torch.tensor([]))  # nothing new: same value
    assert t.dispersion == pytest.approx(expected)
    t.load_state_dict({"returns": [5.0, 5.0, 5.0], "episodes_since": 3})
    assert t.dispersion == 0.0 and t.ready()
