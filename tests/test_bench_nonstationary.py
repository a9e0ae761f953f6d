"""The non-stationary bridge benchmark harness (benchmarks/nonstationary.py) on a tiny budget."""

import importlib.util
import json
from pathlib import Path

import pytest

PATH = Path(__file__).resolve().parent.parent / "benchmarks" / "nonstationary.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_nonstationary", PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _tiny(bench, **over):
    s = dict(bench.SETTINGS, total_steps=400, buffer_size=400, learning_starts=100, eval_points=4)
    s.update(over)
    return s


@pytest.mark.slow
def test_coin_run_records_switch_evals_and_iterations(bench):
    spec = dict(
        kind="coin",
        offset=dict(terminal_correction=True),
        coin=dict(trigger={"class": "ScheduleTrigger", "args": {"every": 20}}, bonus_rule=0.2),
    )
    r = bench.run_one("sched", spec, 0, _tiny(bench), code={"commit": "x", "dirty": False})
    assert r["switch_at_step"] == 200
    assert [e[0] for e in r["evals"]] == [100, 200, 300, 400]
    # the evaluation runs in the layout in force: the switch happens after 200 steps
    assert [e[2] for e in r["evals"]] == ["stationary", "changed", "changed", "changed"]
    assert r["coin_iterations"], "a schedule of 20 episodes fires within 400 steps"
    steps = [it[0] for it in r["coin_iterations"]]
    assert steps == sorted(steps) and all(0 < s <= 400 for s in steps)
    assert r["final_offset"] == pytest.approx(r["coin_iterations"][-1][2])
    assert r["episodes"] and all(0 < e[0] <= 400 for e in r["episodes"])
    # the controller's metrics at each evaluation: the offset there is the logged one
    assert [m[0] for m in r["coin_metrics"]] == [100, 200, 300, 400]
    assert [m[1]["coin/offset"] for m in r["coin_metrics"]] == [o[1] for o in r["offset"]]
    assert r["coin_metrics"][-1][1]["coin/iterations"] == len(r["coin_iterations"])


@pytest.mark.slow
def test_coin_with_egreedy_acting_dithers(bench):
    """acting="egreedy": the same DualCOIN and offset, actions from an annealed
    epsilon-greedy module: the episodes differ from greedy acting's on the same seed."""
    coin = dict(trigger={"class": "ScheduleTrigger", "args": {"every": 20}}, bonus_rule=0.2)
    greedy = dict(kind="coin", offset=dict(terminal_correction=True), coin=coin)
    code = {"commit": "x", "dirty": False}
    a = bench.run_one("greedy-acting", greedy, 0, _tiny(bench), code=code)
    b = bench.run_one("egreedy-acting", {**greedy, "acting": "egreedy"}, 0, _tiny(bench), code=code)
    assert b["coin_iterations"] and b["spec"]["acting"] == "egreedy"
    assert a["episodes"] != b["episodes"]
    again = bench.run_one("greedy-acting", greedy, 0, _tiny(bench), code=code)
    assert again["episodes"] == a["episodes"]  # deterministic: the acting made the difference


@pytest.mark.slow
def test_sweep_is_resumable_and_summarised(bench, tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "SETTINGS", _tiny(bench))
    out = tmp_path / "res"
    bench.main(["run", "--strategies", "greedy", "--seeds", "0", "--out", str(out)])
    path = out / "runs" / "greedy__seed0.json"
    first = json.loads(path.read_text())
    assert first["strategy"] == "greedy" and first["seed"] == 0
    bench.main(["run", "--strategies", "greedy", "--seeds", "0", "--out", str(out)])
    assert json.loads(path.read_text())["wall_s"] == first["wall_s"]  # skipped, not redone
    bench.main(["summary", str(out)])
    text = (out / "summary.md").read_text()
    assert "| greedy | 1 |" in text


def test_unknown_strategy_is_refused(bench, tmp_path):
    with pytest.raises(KeyError, match="unknown strategy 'nope'"):
        bench.main(["run", "--strategies", "nope", "--out", str(tmp_path)])
