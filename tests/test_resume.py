"""Checkpoint and resume of a training run: killed with SIGKILL, resumed, same result."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_coin.checkpoint import CheckpointError, load_checkpoint
from torchrl_coin.training import DQNConfig, train_dqn

# a short CartPole run with a loose continual dispersion trigger, so that COIN iterates
# several times
ARGS = [
    "train",
    "--env", "CartPole-v1",
    "--strategy", "dual-coin",
    "--steps", "2400",
    "--seed", "1",
    "--hidden", "32", "32",
    "--learning-starts", "300",
    "--trigger", "dispersion",
    "--bonus-rule", "paper",
    "--dispersion-threshold", "0.5",
    "--window", "5",
    "--checkpoint-every", "300",
    "--no-progress",
]  # fmt: skip
NAME = "CartPole-v1__dual-coin__1"


#: runs the command line, SIGKILLing the process as soon as a second checkpoint is written
KILL_AFTER_SECOND_CHECKPOINT = """
import os, signal, sys
import torchrl_coin.training.dqn as loop
from torchrl_coin.cli import main
saved = []
def save_then_die(path, state):
    loop_save(path, state)
    saved.append(state["frames"])
    if len(saved) == 2:
        os.kill(os.getpid(), signal.SIGKILL)
loop_save = loop.save_checkpoint
loop.save_checkpoint = save_then_die
sys.exit(main(sys.argv[1:]))
"""


def cli(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "torchrl_coin.cli", *ARGS, "--out", str(out), *extra]
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)


def finish(proc: subprocess.Popen, timeout: float = 600) -> str:
    out, _ = proc.communicate(timeout=timeout)
    text = out.decode(errors="replace")
    assert proc.returncode == 0, text[-3000:]
    return text


@pytest.mark.slow
def test_sigkilled_run_resumes_to_the_uninterrupted_result(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    ref = cli(whole)
    # the victim kills itself with SIGKILL right after its second checkpoint is on disk:
    # mid-run, at a point that does not depend on how busy the machine is
    victim = subprocess.Popen(
        [sys.executable, "-c", KILL_AFTER_SECOND_CHECKPOINT, *ARGS, "--out", str(killed)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONHASHSEED": "0"},
    )
    out, _ = victim.communicate(timeout=600)
    assert victim.returncode == -signal.SIGKILL, out.decode(errors="replace")[-3000:]
    (ckpt,) = killed.glob(f"{NAME}__*/checkpoint.ckpt")
    state = load_checkpoint(ckpt)  # a complete checkpoint, never a half-written one
    killed_at = state["frames"]
    assert 0 < killed_at < 2400
    run_dir = ckpt.parent
    assert not (run_dir / "summary.json").exists()
    finish(ref)
    text = finish(cli(killed, "--resume"))
    assert f"writing to {run_dir}" in text  # the newest matching run folder, continued
    assert [d.name for d in killed.iterdir()] == [run_dir.name]
    (whole_dir,) = whole.iterdir()
    a = json.loads((whole_dir / "summary.json").read_text())
    b = json.loads((run_dir / "summary.json").read_text())
    assert b["resumed_at"] == killed_at and a["resumed_at"] is None
    assert a["coin_iterations"] >= 2, "the run should iterate COIN a few times"
    # the same COIN iterations (step, bonus, offset) and the same episodes as the uninterrupted run
    assert b["coin_history"] == a["coin_history"]
    assert b["coin_iterations"] == a["coin_iterations"]
    assert b["final_offset"] == a["final_offset"]
    assert (run_dir / "returns.csv").read_text() == (whole_dir / "returns.csv").read_text()


@pytest.mark.slow
def test_checkpoint_holds_the_coin_state(tmp_path):
    cfg = DQNConfig(total_steps=600, learning_starts=100, hidden=(8,), seed=0)
    path = tmp_path / "run.ckpt"
    res = train_dqn(cfg, checkpoint_path=path, checkpoint_every=200)
    state = load_checkpoint(path)
    assert state["frames"] == 600
    coin = state["parts"]["coin"]
    assert float(coin["offset"]) == pytest.approx(res.final_offset)
    assert len(coin["history"]) == res.iterations
    assert state["parts"]["replay_buffer"]["len"] == 600
    # resuming a finished run trains nothing more and returns the same result
    again = train_dqn(cfg, checkpoint_path=path, resume=True)
    assert again.episode_returns == res.episode_returns and again.resumed_at == 600


def test_resume_refuses_other_settings_and_bad_files(tmp_path):
    cfg = DQNConfig(total_steps=300, learning_starts=100, hidden=(8,), seed=0)
    path = tmp_path / "run.ckpt"
    train_dqn(cfg, checkpoint_path=path)
    before = path.read_bytes()
    other = DQNConfig(total_steps=300, learning_starts=100, hidden=(8,), seed=1)
    with pytest.raises(CheckpointError, match="seed"):
        train_dqn(other, checkpoint_path=path, resume=True)
    assert path.read_bytes() == before  # a refused resume leaves the checkpoint alone
    with pytest.raises(ValueError, match="checkpoint_path"):
        train_dqn(cfg, resume=True)
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot read"):
        train_dqn(cfg, checkpoint_path=bad, resume=True)
    torch.save({"format": "x"}, bad)
    with pytest.raises(CheckpointError, match="not a torchrl-coin checkpoint"):
        train_dqn(cfg, checkpoint_path=bad, resume=True)


def test_checkpoint_with_terminal_correction_resumes_as_its_terminal_mode(tmp_path):
    from torchrl_coin.checkpoint import save_checkpoint
    from torchrl_coin.training.state import load_resume_state

    cfg = DQNConfig(total_steps=300, learning_starts=100, hidden=(8,), terminal="closed-form")
    path = tmp_path / "run.ckpt"
    train_dqn(cfg, checkpoint_path=path)
    state = load_checkpoint(path)
    # as a checkpoint from before terminal_correction was removed spelled the same run
    state["config"] = {**state["config"], "terminal": None, "terminal_correction": True}
    save_checkpoint(path, state)
    assert load_resume_state(path, cfg)["frames"] == 300
    with pytest.raises(CheckpointError, match="terminal: 'closed-form' in the checkpoint"):
        load_resume_state(path, DQNConfig(total_steps=300, learning_starts=100, hidden=(8,)))


@pytest.mark.slow
def test_cli_resume_without_checkpoint_is_a_usage_error(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "torchrl_coin.cli", "train", "--steps", "10", "--resume",
         "--out", str(tmp_path), "--no-progress"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "no checkpoint" in proc.stderr


@pytest.mark.parametrize(
    "fields",
    [
        dict(strategy="egreedy", n_steps=3),
        dict(strategy="dual-coin", prioritized=True, double_dqn=True),
        dict(strategy="boltzmann", frames_per_batch=2),
        dict(strategy="optimistic-norm"),
    ],
)
@pytest.mark.slow
def test_resume_from_a_mid_run_checkpoint_is_exact(tmp_path, monkeypatch, fields):
    import shutil

    import torchrl_coin.training.dqn as dqn

    cfg = DQNConfig(total_steps=900, learning_starts=100, hidden=(16,), seed=2, **fields)
    full = train_dqn(cfg)
    mid = tmp_path / "mid.ckpt"
    real_save = dqn.save_checkpoint

    def keep_first(path, state):  # a copy of the first mid-run checkpoint
        out = real_save(path, state)
        if state["episode_boundary"] and not mid.exists():
            shutil.copy(path, mid)
        return out

    monkeypatch.setattr(dqn, "save_checkpoint", keep_first)
    train_dqn(cfg, checkpoint_path=tmp_path / "run.ckpt", checkpoint_every=300)
    monkeypatch.setattr(dqn, "save_checkpoint", real_save)
    resumed = train_dqn(cfg, checkpoint_path=mid, resume=True)
    assert 0 < resumed.resumed_at < 900
    assert resumed.episode_returns == full.episode_returns
    assert resumed.episode_steps == full.episode_steps


@pytest.mark.slow
def test_n_step_checkpoint_that_stored_every_key_resumes_exactly(tmp_path, monkeypatch):
    """Before n-step runs kept only the keys read, their checkpoints held every key of
    each frame (and of the transform's pending window); such a checkpoint resumes into
    the reduced buffer with the uninterrupted run's result."""
    import shutil

    import torchrl_coin.training._pipeline as pipeline
    import torchrl_coin.training.dqn as dqn

    cfg = DQNConfig(
        total_steps=900, learning_starts=100, hidden=(16,), seed=2, strategy="egreedy", n_steps=3
    )
    full = train_dqn(cfg)
    mid = tmp_path / "mid.ckpt"
    real_save, real_keys = dqn.save_checkpoint, pipeline.stored_keys

    def keep_first(path, state):
        out = real_save(path, state)
        if state["episode_boundary"] and not mid.exists():
            shutil.copy(path, mid)
        return out

    monkeypatch.setattr(dqn, "save_checkpoint", keep_first)
    monkeypatch.setattr(pipeline, "stored_keys", lambda *a, **k: None)  # the old behaviour
    train_dqn(cfg, checkpoint_path=tmp_path / "run.ckpt", checkpoint_every=300)
    from torchrl_coin.checkpoint import load_checkpoint

    stored = load_checkpoint(mid)["parts"]["replay_buffer"]["data"]
    assert "episode_reward" in stored["next"]  # the old checkpoint holds every key
    monkeypatch.setattr(dqn, "save_checkpoint", real_save)
    monkeypatch.setattr(pipeline, "stored_keys", real_keys)
    resumed = train_dqn(cfg, checkpoint_path=mid, resume=True)
    assert 0 < resumed.resumed_at < 900
    assert resumed.episode_returns == full.episode_returns


@pytest.mark.slow
@pytest.mark.parametrize("n_steps", [1, 3])
def test_mid_episode_checkpoint_when_no_episode_ends_on_a_batch_boundary(
    tmp_path, monkeypatch, n_steps
):
    """Episode ends that never fall on a batch's last frame still give checkpoints.

    With ``checkpoint_every=1`` and 7 frames per batch a checkpoint is due at every batch;
    a batch whose last frame is not an episode end gets a mid-episode checkpoint. Resuming
    from one warns, drops the interrupted episode and trains to the end of the budget.
    """
    import shutil

    import torchrl_coin.training.dqn as dqn

    cfg = DQNConfig(
        total_steps=700, learning_starts=100, hidden=(16,), seed=4, frames_per_batch=7,
        n_steps=n_steps,
    )  # fmt: skip
    full = train_dqn(cfg)
    mid = tmp_path / "mid.ckpt"
    real_save = dqn.save_checkpoint

    def keep_mid_episode(path, state):  # a copy of the first mid-episode one after 300 steps
        out = real_save(path, state)
        if not state["episode_boundary"] and 300 <= state["frames"] < 700 and not mid.exists():
            shutil.copy(path, mid)
        return out

    monkeypatch.setattr(dqn, "save_checkpoint", keep_mid_episode)
    train_dqn(cfg, checkpoint_path=tmp_path / "run.ckpt", checkpoint_every=1)
    monkeypatch.setattr(dqn, "save_checkpoint", real_save)
    assert mid.is_file(), "expected a mid-episode checkpoint"
    at = load_checkpoint(mid)["frames"]
    with pytest.warns(UserWarning, match="mid-episode checkpoint"):
        resumed = train_dqn(cfg, checkpoint_path=mid, resume=True)
    assert resumed.resumed_at == at and not resumed.resumed_exact
    # the episodes finished before the checkpoint are kept as they were
    before = [s for s in full.episode_steps if s <= at]
    assert resumed.episode_steps[: len(before)] == before
    assert resumed.episode_returns[: len(before)] == full.episode_returns[: len(before)]
    # the interrupted episode is dropped: the next recorded one starts after the checkpoint
    nxt = resumed.episode_steps[len(before)]
    assert nxt > at and nxt - at == resumed.episode_returns[len(before)]  # CartPole: +1 per step
    assert resumed.episode_steps[-1] <= 700


@pytest.mark.slow
def test_episode_end_checkpoints_stay_exact(tmp_path):
    cfg = DQNConfig(total_steps=500, learning_starts=100, hidden=(16,), seed=4)
    res = train_dqn(cfg, checkpoint_path=tmp_path / "run.ckpt", checkpoint_every=100)
    assert res.resumed_exact
    assert load_checkpoint(tmp_path / "run.ckpt")["frames"] == 500
