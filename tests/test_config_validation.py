"""``DQNConfig.validate``: every bad value is refused with the field's name, before a run."""

import math

import pytest

from torchrl_coin.coin import ScheduleTrigger
from torchrl_coin.training import DQNConfig


@pytest.mark.parametrize(
    "field, value",
    [
        ("lr", 0.0),
        ("lr", math.nan),
        ("eps_init", 1.5),
        ("eps_end", -0.1),
        ("eps_fraction", 0.0),
        ("shift", math.inf),
        ("eps_b", -1.0),
        ("dispersion_threshold", math.nan),
        ("max_offset", -0.5),
        ("max_offset_ratio", "1"),
        ("window", 0),
        ("min_episodes_between", -1),
        ("learning_starts", 2.5),
        ("bonus_rule", "optimal"),
        ("bonus_rule", -0.2),
        ("bonus_rule", True),
        ("trigger", "td-error"),
        ("other_actions_weight", -1.0),
    ],
)
def test_bad_value_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        DQNConfig(**{field: value}).validate()


@pytest.mark.parametrize(
    "fields",
    [
        {},
        {
            "bonus_rule": 0.0,
            "eps_b": 0.0,
        },  # the no-offset ablation (benchmarks/results/coin_defaults)
        {"bonus_rule": "paper", "trigger": "dispersion", "max_offset_ratio": 1.0},
        {"trigger": ScheduleTrigger(1000, unit="steps"), "min_episodes_between": 0},
        {"other_actions_weight": 0.0, "loss": "all-action"},
    ],
)
def test_good_values_pass(fields):
    DQNConfig(**fields).validate()


@pytest.mark.parametrize(
    ("value", "spelled"),
    [(True, "terminal='closed-form'"), (False, "terminal='plain'"), (None, "terminal=None")],
)
def test_removed_terminal_correction_names_its_spelling(value, spelled):
    with pytest.raises(TypeError, match="terminal_correction was removed") as err:
        DQNConfig(terminal_correction=value)
    assert spelled in str(err.value)


def test_removed_terminal_correction_with_another_value_names_both_spellings():
    with pytest.raises(TypeError, match=r"terminal='closed-form'.*terminal='plain'"):
        DQNConfig(seed=1, terminal_correction="yes")
