"""The public surface: a small top level, the COIN parts in ``torchrl_coin.coin``, the
experimental options in ``torchrl_coin.experimental``, and one way to name each trigger."""

from __future__ import annotations

import pytest

import torchrl_coin
from torchrl_coin import coin, experimental
from torchrl_coin.coin import TRIGGER_NAMES, make_trigger


def test_the_top_level_is_small_and_every_name_resolves():
    assert len(torchrl_coin.__all__) <= 20
    for name in torchrl_coin.__all__:
        assert getattr(torchrl_coin, name) is not None
    for name in ("RewardOffset", "DualCOIN", "TabularCOIN", "QTable", "COINKeys", "OffsetGuard"):
        assert name in torchrl_coin.__all__
    # the COIN parts live in torchrl_coin.coin, not at the top level
    for name in ("ScheduleTrigger", "ConvergedTrigger", "AllOf", "DualBonus"):
        assert name in coin.__all__ and not hasattr(torchrl_coin, name)
    assert experimental.__all__ == ["AbsorbingRewardOffset"]


@pytest.mark.parametrize("alias", ["oneshot", "reference"])
def test_only_the_documented_trigger_names_are_accepted(alias):
    assert alias not in TRIGGER_NAMES
    with pytest.raises(ValueError, match="unknown trigger"):
        make_trigger(alias)
    assert type(make_trigger("one-shot")).__name__ == "OneShotTrigger"
