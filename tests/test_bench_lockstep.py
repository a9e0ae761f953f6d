"""The lockstep benchmark runs two DQN loops by turns in one process, each timed by its own
thread's CPU clock."""

from __future__ import annotations

import json
import os
import threading

import pytest
import throughput  # benchmarks/ is on the path (conftest.py)

from coinbench import lockstep as lockstep_module
from coinbench.lockstep import lockstep
from torchrl_coin.training import DQNConfig


def _config(**kwargs) -> DQNConfig:
    return DQNConfig(
        env_id="CartPole-v1", total_steps=300, learning_starts=100, hidden=(16,), **kwargs
    )


def test_the_loops_take_turns_of_the_given_steps(monkeypatch):
    seen: list[tuple[str, int]] = []
    cpus: set[int] = set()
    turns_class = lockstep_module._Turns
    allowed = os.sched_getaffinity(0)

    class Recording(turns_class):
        def hand_on(self, name, finished=False):
            seen.append((name, finished))
            cpus.update(os.sched_getaffinity(0))  # in the side's thread
            super().hand_on(name, finished)

    monkeypatch.setattr(lockstep_module, "_Turns", Recording)
    out = lockstep({"a": _config(), "b": _config(strategy="egreedy")}, turn_steps=50)
    assert out["a"]["steps"] == out["b"]["steps"] == 300
    for side in out.values():
        assert 0 < side["cpu_s_after"] < side["cpu_s"]
        assert side["us_per_step_after"] == pytest.approx(side["cpu_s_after"] / 200 * 1e6)
    # six turns each (the last hand-over is the end), alternating a, b, a, b, ...
    names = [name for name, finished in seen if not finished]
    assert names == ["a", "b"] * 6
    assert sorted(name for name, finished in seen if finished) == ["a", "b"]
    assert threading.active_count() == 1  # both threads ended
    assert cpus == {min(allowed)}  # both sides ran on one CPU
    assert os.sched_getaffinity(0) == allowed  # and the process may use all again


def test_runs_of_other_lengths_and_a_bad_turn_are_refused():
    with pytest.raises(ValueError, match="same steps"):
        lockstep({"a": _config(), "b": DQNConfig(env_id="CartPole-v1", total_steps=400)})
    with pytest.raises(ValueError, match="turn_steps"):
        lockstep({"a": _config(), "b": _config()}, turn_steps=0)


def test_an_error_in_one_loop_is_raised_and_the_other_ends(monkeypatch):
    import torchrl_coin.training.dqn as dqn

    build = dqn.build_pipeline

    def failing(config):
        p = build(config)
        if config.strategy == "egreedy":
            p.update = lambda sample: (_ for _ in ()).throw(RuntimeError("update failed"))
        return p

    monkeypatch.setattr(dqn, "build_pipeline", failing)
    with pytest.raises(RuntimeError, match="update failed"):
        lockstep({"a": _config(), "b": _config(strategy="egreedy")})
    assert threading.active_count() == 1


@pytest.mark.slow
def test_throughput_lockstep_writes_the_ratio_per_repeat(tmp_path):
    out = tmp_path / "t.json"
    argv = ["--coin", "recommended", "--lockstep", "--repeats", "2", "--steps", "1200"]
    throughput.main([*argv, "--turn-steps", "100", "--json", str(out)])
    result = json.loads(out.read_text())
    assert len(result["ratios_coin_over_egreedy"]) == 2
    for ratio, coin, egreedy in zip(
        result["ratios_coin_over_egreedy"], result["runs"]["dual-coin"], result["runs"]["egreedy"]
    ):
        assert ratio == pytest.approx(egreedy["us_per_step_after"] / coin["us_per_step_after"])
        assert coin["steps"] == egreedy["steps"] == 1200
    assert result["code"]["commit"] is not None and result["coin_strategy"] == "dual-coin-egreedy"


@pytest.fixture
def seen_configs(monkeypatch) -> list[dict]:
    """The configurations of every lockstep run ``throughput.py`` starts, in order."""
    seen: list[dict] = []

    def recording(configs, **kwargs):
        seen.append(dict(configs))
        return lockstep(configs, **kwargs)

    monkeypatch.setattr(lockstep_module, "lockstep", recording)
    return seen


@pytest.mark.slow
def test_throughput_lockstep_check_of_the_instrument_runs_one_loop_twice(tmp_path, seen_configs):
    # --coin egreedy: epsilon-greedy on both sides, the same configuration
    seen = seen_configs
    out = tmp_path / "t.json"
    argv = ["--coin", "egreedy", "--lockstep", "--repeats", "1", "--steps", "1200"]
    throughput.main([*argv, "--turn-steps", "100", "--json", str(out)])
    result = json.loads(out.read_text())
    (configs,) = seen
    assert configs["dual-coin"] == configs["egreedy"]
    assert configs["egreedy"].strategy == "egreedy" and result["coin_strategy"] == "egreedy"
    a, b = result["runs"]["dual-coin"][0], result["runs"]["egreedy"][0]
    assert a["steps"] == b["steps"] == 1200 and a["episodes"] > 0 and b["episodes"] > 0
    assert result["ratios_coin_over_egreedy"][0] == pytest.approx(
        b["us_per_step_after"] / a["us_per_step_after"]
    )


def test_hand_written_loops_take_turns_and_are_timed_from_their_own_step():
    from coinbench.lockstep import lockstep_loops

    order: list[str] = []

    def loop_of(name, batches):
        def loop(tick):
            for _ in range(batches):
                order.append(name)
                tick(10)
            return {"batches": batches}

        return loop

    out = lockstep_loops(
        {"a": loop_of("a", 6), "b": loop_of("b", 4)}, turn_steps=20, from_step={"a": 0, "b": 20}
    )
    assert order == ["a", "a", "b", "b", "a", "a", "b", "b", "a", "a"]  # b ends first
    assert (out["a"]["steps"], out["b"]["steps"]) == (60, 40)
    assert out["a"]["batches"] == 6 and out["b"]["batches"] == 4
    assert out["b"]["cpu_s_after"] <= out["b"]["cpu_s"]


def test_an_error_in_a_hand_written_loop_is_raised_and_the_other_ends():
    from coinbench.lockstep import lockstep_loops

    def fine(tick):
        for _ in range(5):
            tick(10)
        return {}

    def failing(tick):
        tick(10)
        raise RuntimeError("loop failed")

    with pytest.raises(RuntimeError, match="loop failed"):
        lockstep_loops({"a": fine, "b": failing}, turn_steps=10)
    assert threading.active_count() == 1


def test_throughput_lockstep_takes_the_loop_layout_for_both_sides(tmp_path, seen_configs):
    seen = seen_configs
    out = tmp_path / "t.json"
    argv = ["--coin", "recommended", "--lockstep", "--repeats", "1", "--steps", "1200"]
    layout = ["--frames-per-batch", "100", "--updates-per-frame", "0.1", "--batch-size", "64"]
    throughput.main([*argv, *layout, "--json", str(out)])
    result = json.loads(out.read_text())
    (configs,) = seen
    for config in configs.values():
        assert (config.frames_per_batch, config.updates_per_frame, config.batch_size) == (
            100,
            0.1,
            64,
        )
    assert (result["updates_per_frame"], result["batch_size"]) == (0.1, 64)
    with pytest.raises(SystemExit):  # the layout options belong to --lockstep
        throughput.main(["--updates-per-frame", "0.1"])
