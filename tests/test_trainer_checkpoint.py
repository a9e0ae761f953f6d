"""TorchRL's Trainer checkpoints save and restore DualCOIN's state once it is registered.

``DualCOIN.register`` calls ``trainer.register_module``: both of TorchRL's checkpoint
paths (the unified ``torchrl.checkpoint.Checkpoint`` and the legacy ``CKPT_BACKEND``
file) then carry the controller's state, trigger included, with no extra wiring.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest
import torch
from torchrl.checkpoint import Checkpoint

from torchrl_coin.coin import ScheduleTrigger

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))


def build():
    from dqn_trainer_coin import build as build_trainer

    return build_trainer(
        600, progress=False, trigger=ScheduleTrigger(3), bonus_rule="paper", num_states=64
    )


def assert_same_state(a, b, path="state"):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, torch.as_tensor(b)), path
    elif isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            assert_same_state(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_state(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and a != a:
        assert b != b, path  # both NaN
    else:
        assert a == b, path


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("unified", [True, False], ids=["Checkpoint", "legacy-file"])
def test_trainer_checkpoint_restores_dual_coin(tmp_path, unified):
    trainer, coin = build()
    if unified:
        trainer.checkpoint = Checkpoint()
    trainer.save_trainer_file = tmp_path / "ckpt"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trainer.train()  # saves at the end of training
    saved = coin.state_dict()
    assert coin.iterations >= 1 and saved["coin"]["trigger"]  # there is trigger state to restore
    if unified:
        assert "trainer_module.dual_coin" in trainer.checkpoint.components

    resumed, fresh = build()
    assert fresh.iterations == 0
    if unified:
        resumed.checkpoint = Checkpoint()
    resumed.load_from_file(tmp_path / "ckpt")
    assert_same_state(saved, fresh.state_dict())
    assert fresh.iterations == coin.iterations
    # the RewardOffset that the replay buffer samples through carries the restored offset
    assert float(fresh.reward_offset.offset) == pytest.approx(coin.offset)
