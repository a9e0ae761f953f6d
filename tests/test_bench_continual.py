"""The continual-optimism harness (benchmarks/continual.py) on a tiny budget, and its
survival statistics (benchmarks/coinbench/survival.py)."""

import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from coinbench.survival import kaplan_meier, logrank, paired_mean_diff_ci, paired_share_diff_ci

ROOT = Path(__file__).resolve().parent.parent
PATH = ROOT / "benchmarks" / "continual.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_continual", PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_logrank_by_hand():
    # one event at 1 in a, b censored at 2: O - E = 1/2, V = 1/4, chi2 = 1
    chi2, p = logrank([1], [None], budget=2)
    assert chi2 == pytest.approx(1.0)
    assert p == pytest.approx(math.erfc(math.sqrt(0.5)))
    # the same curves give no evidence; no event at all gives none either
    assert logrank([5, 10], [5, 10], budget=20)[0] == pytest.approx(0.0)
    assert math.isnan(logrank([None], [None], budget=20)[1])


def test_kaplan_meier_counts_censored_runs_at_risk():
    assert kaplan_meier([10, None, 30, None], budget=100) == [(10, 0.25), (30, 0.5)]
    with pytest.raises(ValueError, match="event times"):
        kaplan_meier([200], budget=100)


def test_paired_share_diff():
    est, lo, hi = paired_share_diff_ci([True, True, False], [True, False, False])
    assert est == pytest.approx(1 / 3) and lo <= est <= hi
    with pytest.raises(ValueError, match="equally long"):
        paired_share_diff_ci([True], [True, False])


def test_paired_mean_diff_resamples_pairs():
    # the same shift on every seed: the CI is that shift, however far apart the seeds are
    est, lo, hi = paired_mean_diff_ci([-110.0, -150.0, -190.0], [-120.0, -160.0, -200.0])
    assert est == pytest.approx(10.0) and lo == pytest.approx(10.0) and hi == pytest.approx(10.0)
    est, lo, hi = paired_mean_diff_ci([0.0, 0.0, 10.0, 10.0], [5.0, 5.0, 5.0, 5.0])
    assert est == pytest.approx(0.0) and lo < 0.0 < hi


@pytest.mark.slow
def test_nonstationary_run_writes_its_endpoints(tmp_path, bench):
    out = tmp_path / "c"
    cmd = [
        sys.executable,
        str(PATH),
        "--task",
        "nonstationary",
        "--arm",
        "schedule",
        "reward-shift",
        "--seed",
        "0",
        "--out",
        str(out),
        "--total-steps",
        "2000",
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    run = json.loads((out / "runs" / "nonstationary__schedule__seed0.json").read_text())
    assert isinstance(run["reached_new_optimum"], bool)
    assert isinstance(run["iterations"], int)
    assert run["switch_at_step"] == 1000
    assert run["arm"] == "schedule" and run["seed"] == 0
    # the schedule fires every 3,000 steps: none within 2,000
    assert run["iterations"] == 0 and run["final_offset"] == pytest.approx(0.1)
    assert len(run["new_pairs_per_1000"]) == 2 and run["pairs_seen"] == sum(
        run["new_pairs_per_1000"]
    )
    shift = json.loads((out / "runs" / "nonstationary__reward-shift__seed0.json").read_text())
    # without iterations the optimism reference is the greedy policy at the switch
    assert len(shift["optimism_marks"]) == 1 and shift["final_offset"] == pytest.approx(0.5)
    # resumable: a second call skips both runs
    again = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    assert again.stdout.count("skip ") == 2
    text = bench.summarize(bench.load_runs(out))
    assert "| nonstationary | schedule | 1 |" in text


def test_state_action_pairs_for_integer_and_one_hot_actions(bench):
    import torch
    from tensordict import TensorDict

    td = TensorDict({"state": torch.tensor(5), "action": torch.tensor(3)}, [])
    assert bench.state_action(td) == (5, 3)
    td = TensorDict({"state": torch.tensor(5), "action": torch.tensor([0, 0, 1, 0])}, [])
    assert bench.state_action(td) == (5, 2)


def test_unknown_arm_is_refused(tmp_path):
    cmd = [sys.executable, str(PATH), "--task", "bridge11", "--arm", "nope", "--seed", "0"]
    r = subprocess.run(
        [*cmd, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode != 0 and "unknown arm 'nope'" in r.stderr


def test_escape_after_first_iteration_pairs_the_runs(bench):
    evals = [[1500, 10.0], [3000, 10.0], [4500, 30.0], [6000, 30.0]]
    cand = dict(coin_iterations=[[3000, 1.0, 1.1]], evals=evals, switch_at_step=6000)
    base = dict(coin_iterations=[], evals=[[1500, 10.0], [3000, 10.0], [4500, 10.0], [6000, 30.0]])
    assert bench.escape_after_first_iteration(cand, base) == (True, False, True, True)
    at_30 = dict(cand, evals=[[1500, 30.0], [3000, 30.0], [4500, 0.0], [6000, 0.0]])
    assert bench.escape_after_first_iteration(at_30, base) is None  # not at +10 then
    assert bench.escape_after_first_iteration(dict(cand, coin_iterations=[]), base) is None


@pytest.mark.slow
def test_absorbing_arm_learns_its_terminal_value(tmp_path, bench):
    # the lagging terminal value is advanced once per update towards -B / (1 - gamma)
    run = bench.run_one("bridge11", "coin-dqn-absorbing", 0, code={}, total_steps=1500)
    absorbing = run["coin_metrics"]["coin/absorbing_value"]
    closed_form = -run["final_offset"] / (1 - run["settings"]["gamma"])
    assert closed_form < absorbing < 0.0
    assert bench.ARMS["no-iterations-dqn-absorbing"]["offset"] == {"terminal": "absorbing"}
    assert "no-iterations-dqn-absorbing" in bench.COMPARISONS["coin-dqn-absorbing"]
