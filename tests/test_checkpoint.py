"""Checkpoints: atomic writes, weights_only loading, clear errors, a DualCOIN round trip."""

import argparse
import pickle

import pytest
import torch

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_coin.coin import ScheduleTrigger


def test_dual_coin_state_survives_a_checkpoint(tmp_path):
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.3,
        trigger=ScheduleTrigger(2),
        start=None,
    )
    coin.reward_offset.offset.fill_(1.7)
    coin.coin.iterations = 4
    path = save_checkpoint(tmp_path / "run.ckpt", {"coin": coin.state_dict(), "frames": 12})
    assert [p.name for p in tmp_path.iterdir()] == ["run.ckpt"]  # no temporary file left
    state = load_checkpoint(path)
    other = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.3,
        trigger=ScheduleTrigger(2),
        start=None,
    )
    other.load_state_dict(state["coin"])
    assert other.offset == pytest.approx(1.7) and other.iterations == 4
    assert state["frames"] == 12


def test_a_failed_write_keeps_the_previous_checkpoint(tmp_path):
    path = save_checkpoint(tmp_path / "run.ckpt", {"frames": 1})

    class Unsaveable:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        save_checkpoint(path, {"frames": 2, "bad": Unsaveable()})
    assert load_checkpoint(path)["frames"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["run.ckpt"]


def test_pickled_objects_are_not_executed(tmp_path):
    path = tmp_path / "evil.ckpt"

    # any class outside the weights-only allow-list is refused, not instantiated
    state = {"x": argparse.Namespace(a=1)}
    torch.save({"format": "torchrl-coin-checkpoint-v1", "state": state}, path, pickle_module=pickle)
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(path)


def test_missing_foreign_and_damaged_files(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "nope.ckpt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a torchrl-coin checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "half.ckpt").write_bytes(b"\x80\x02garbage")
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path / "half.ckpt")
