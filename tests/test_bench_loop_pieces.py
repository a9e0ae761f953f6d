"""The loop-pieces benchmark runs its sides and sums COIN's own calls and the cost of a
buffer transform that does nothing."""

from __future__ import annotations

import json

import loop_pieces  # benchmarks/ is on the path (conftest.py)
import pytest


@pytest.mark.slow
def test_loop_pieces_reports_coin_calls_and_the_noop_transform(tmp_path):
    out = tmp_path / "p.json"
    argv = ["--steps", "1100", "--repeats", "1", "--floor", "--json", str(out)]
    assert loop_pieces.main(argv) == 0
    result = json.loads(out.read_text())
    extra = result["coin_minus_egreedy_us_per_step"]
    assert result["coin_calls_us_per_step"] == pytest.approx(
        sum(extra[k] for k in loop_pieces.COIN_CALLS)
    )
    egreedy = result["median_us_per_step"]["egreedy"]["total"]
    assert result["ratio_by_coin_calls"] == pytest.approx(
        egreedy / (egreedy + result["coin_calls_us_per_step"])
    )
    coin = result["median_us_per_step"]["dual-coin-egreedy"]
    assert coin["coin.observe"] > 0 and coin["coin.step"] > 0  # the controller was timed
    assert "coin.observe" not in result["median_us_per_step"]["egreedy"] or (
        result["median_us_per_step"]["egreedy"]["coin.observe"] == 0.0
    )
    noop = result["median_us_per_step"][loop_pieces.FLOOR]
    assert "coin.observe" not in noop or noop["coin.observe"] == 0.0  # epsilon-greedy
    assert result["noop_transform_us_per_step"] == pytest.approx(
        sum(noop[k] - result["median_us_per_step"]["egreedy"][k] for k in ("extend", "sample"))
    )


@pytest.mark.slow
def test_the_noop_transform_side_learns_as_epsilon_greedy():
    import torchrl_coin.training.dqn as dqn
    from torchrl_coin.training import DQNConfig

    config = DQNConfig(env_id="CartPole-v1", strategy="egreedy", total_steps=1500, seed=0)
    plain = dqn.train_dqn(config)
    build = dqn.build_pipeline

    def with_noop(cfg):
        p = build(cfg)
        p.rb = loop_pieces._noop_transform_buffer(cfg)
        return p

    dqn.build_pipeline = with_noop
    try:
        noop = dqn.train_dqn(config)
    finally:
        dqn.build_pipeline = build
    assert noop.episode_returns == plain.episode_returns  # the same learning, bit for bit
    assert len(plain.episode_returns) > 10


@pytest.mark.slow
def test_loop_pieces_in_lockstep_times_every_side_by_its_thread(tmp_path):
    out = tmp_path / "p.json"
    argv = ["--steps", "1100", "--repeats", "1", "--floor", "--lockstep", "--json", str(out)]
    assert loop_pieces.main([*argv, "--turn-steps", "50"]) == 0
    result = json.loads(out.read_text())
    assert result["lockstep"] is True and result["clock"].startswith("thread CPU time")
    median = result["median_us_per_step"]
    assert set(median) == {*loop_pieces.SIDES, loop_pieces.FLOOR}
    for side, pieces in median.items():
        timed = sum(v for k, v in pieces.items() if k not in ("rest", "total"))
        assert 0 < timed < pieces["total"], side
        assert pieces["rest"] == pytest.approx(pieces["total"] - timed)
    assert median["dual-coin-egreedy"]["coin.observe"] > 0
    assert median["egreedy"].get("coin.observe", 0.0) == 0.0
    assert result["code"]["commit"] is not None


def test_loop_pieces_runs_the_loops_at_several_frames_per_batch(tmp_path):
    out = tmp_path / "p.json"
    argv = ["--steps", "1100", "--repeats", "1", "--frames-per-batch", "4", "--json", str(out)]
    assert loop_pieces.main(argv) == 0
    result = json.loads(out.read_text())
    assert result["frames_per_batch"] == 4
    coin = result["median_us_per_step"]["dual-coin-egreedy"]
    assert coin["coin.observe"] > 0 and coin["sample"] > 0
