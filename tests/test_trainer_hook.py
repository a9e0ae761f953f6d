"""DualCOIN registered on TorchRL's DQNTrainer: hooks fire, state is a trainer module."""

import sys
from pathlib import Path

import pytest

from torchrl_coin.coin import ScheduleTrigger

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))


@pytest.mark.filterwarnings("ignore")
def test_dual_coin_on_dqn_trainer():
    from dqn_trainer_coin import build

    trainer, coin = build(
        600,
        progress=False,
        trigger=ScheduleTrigger(3),
        bonus_rule="paper",
        num_states=64,
        start=None,
    )
    assert trainer._modules["dual_coin"] is coin  # in the trainer's checkpoint
    trainer.train()
    assert coin.frames == 600
    assert coin.episodes >= 3
    assert coin.iterations >= 1 and coin.offset > 0.1
    assert "coin/offset" in trainer._log_dict
    assert trainer._log_dict["coin/iterations"][-1] == float(coin.iterations)
