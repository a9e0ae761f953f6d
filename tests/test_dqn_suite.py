"""The six-domain DQN suite: quick mode end to end, resumability, claims, normalised IQM."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import time

import pytest
import torch

from coinbench.stats import iqm
from coinbench import suite
from coinbench.suite import (
    ENVS,
    STRATEGIES,
    SuiteError,
    claim_verdict,
    job_settings,
    normalise,
    plan_sweep,
    run_name,
    stratified_iqm_ci,
)
from torchrl_coin.cli import main as cli_main

_EXTRAS = {"box2d": "Box2D", "minigrid": "minigrid"}


def _available(env: str) -> bool:
    extra = ENVS[env]["extra"]
    return extra is None or importlib.util.find_spec(_EXTRAS[extra]) is not None


AVAILABLE = [e for e in ENVS if _available(e)]


# ------------------------------------------------------------------ quick mode
def test_quick_mode_trains_every_pair_and_writes_outputs(tmp_path, capsys):
    """``run --quick``: every available env x all six strategies train and write CSV/eval/JSON,
    the summary, claims and plots are written; a second call redoes nothing."""
    out = tmp_path / "quick"
    t0 = time.perf_counter()
    code = suite.main(["run", "--quick", "--out", str(out), "--envs", *AVAILABLE])
    took = time.perf_counter() - t0
    log = capsys.readouterr()
    assert code == 0, log.err[-3000:]
    for env in AVAILABLE:
        for strategy in STRATEGIES:
            name = run_name(env, strategy, 0)
            for suffix in (".csv", "_eval.csv", ".json"):
                assert (out / "runs" / f"{name}{suffix}").is_file(), f"{name}{suffix}"
            meta = json.loads((out / "runs" / f"{name}.json").read_text())
            assert meta["settings"]["total_steps"] == suite.QUICK["budget"]
            assert meta["suite"]["quick"] is True
            assert meta["machine"]["torch_threads"] == 1
        assert (out / f"{env}.png").is_file()
    for name in ("summary.md", "summary.csv", "claims.csv", "aggregate.png"):
        assert (out / name).is_file(), name
    claims = (out / "claims.csv").read_text()
    assert claims.count("not enough runs") == 2 * len(suite.CLAIMS)  # 1 seed: no verdict
    print(f"quick mode, {len(AVAILABLE)} envs x {len(STRATEGIES)} strategies: {took:.1f}s")

    # resume: everything is finished, nothing is trained again
    t1 = time.perf_counter()
    finished, failed = suite.run_sweep(
        out, AVAILABLE, list(STRATEGIES), [0], quick=True, log=lambda *_: None
    )
    assert not failed and len(finished) == len(AVAILABLE) * len(STRATEGIES)
    assert time.perf_counter() - t1 < 30


def test_quick_mode_value_family_writes_its_comparison(tmp_path, capsys):
    """Issue 8's variants train in quick mode; a value-family folder gets the with/without
    COIN table and plot instead of the paper's claims (its baselines are not there)."""
    out = tmp_path / "family"
    strategies = ["egreedy", "dual-coin", *suite.VALUE_FAMILY]
    code = suite.main(
        ["run", "--quick", "--out", str(out), "--envs", "CartPole-v1", "--strategies", *strategies]
    )
    assert code == 0, capsys.readouterr().err[-3000:]
    for strategy in strategies:
        meta = json.loads(
            (out / "runs" / f"{run_name('CartPole-v1', strategy, 0)}.json").read_text()
        )
        assert meta["strategy"] == strategy
    for name in ("summary.md", "value_family.csv", "CartPole-v1_value_family.png"):
        assert (out / name).is_file(), name
    assert not (out / "claims.csv").exists()
    text = (out / "summary.md").read_text()
    assert "COIN within each value-based variant" in text and "not judged" in text
    assert "No finished run yet" not in text  # every cell of this folder's plan ran
    rows = (out / "value_family.csv").read_text().splitlines()
    assert len(rows) == 1 + len(suite.VALUE_FAMILY_PAIRS)
    assert all("not enough runs" in r for r in rows[1:])  # one seed


def _fake_run(env, strategy, seed, value, budget=1000):
    steps = list(range(100, budget + 1, 100))
    return {
        "env_id": env,
        "strategy": strategy,
        "seed": seed,
        "settings": {"total_steps": budget},
        "steps": steps,
        "returns": [float(value)] * len(steps),
        "eval_steps": [],
        "eval_returns": [],
    }


def test_value_family_comparison_on_crafted_runs():
    env = "CartPole-v1"
    runs = [_fake_run(env, "egreedy", s, 10 + s) for s in range(3)]
    runs += [_fake_run(env, "dual-coin", s, 30 + s) for s in range(3)]
    runs += [_fake_run(env, "egreedy-per", s, 50 + s) for s in range(3)]
    runs += [_fake_run(env, "dual-coin-per", s, 20 + s) for s in range(3)]
    runs += [_fake_run(env, "egreedy-double-n3", s, 10 + 5 * s) for s in range(3)]
    runs += [_fake_run(env, "dual-coin-double-n3", s, 12 - s) for s in range(2)]
    rows = {r["variant"]: r for r in suite.compare_value_family(runs)}
    assert rows["vanilla DQN"]["effect"] == "COIN better"
    assert rows["vanilla DQN"]["auc_diff"] == pytest.approx(20.0)
    assert rows["vanilla DQN"]["final_diff"] == pytest.approx(20.0)
    assert rows["prioritized replay"]["effect"] == "COIN worse"
    assert rows["prioritized replay"]["auc_diff_hi"] < 0
    assert rows["Double DQN + 3-step"]["effect"] == "not enough runs"  # 2 seeds with COIN
    # a six-domain folder (no value-family runs) gets no comparison
    assert suite.compare_value_family(runs[:6]) == []


def test_quick_mode_covers_all_six_envs():
    """CI must have the extras for the two MiniGrid envs and LunarLander."""
    missing = [e for e in ENVS if not _available(e)]
    if missing:
        needs = ", ".join(f"{e} ({ENVS[e]['extra']})" for e in missing)
        pytest.skip(f"not installed: {needs}")
    assert len(AVAILABLE) == 6


# ------------------------------------------------------------------ resumability
def _finish(out, env, strategy, seed, budget, **settings_overrides):
    """Writes a run's files as a finished run would (only what the planner reads)."""
    name = run_name(env, strategy, seed)
    settings = suite._comparable(job_settings(env, strategy, seed, budget))
    settings.update(settings_overrides)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    (runs / f"{name}.csv").write_text("env_step,episode_return\n10,1.0\n")
    (runs / f"{name}.json").write_text(json.dumps({"settings": settings}))
    return name


def test_plan_skips_finished_runs_and_redoes_half_written_ones(tmp_path):
    env, budget = "CartPole-v1", ENVS["CartPole-v1"]["budget"]
    done = _finish(tmp_path, env, "egreedy", 0, budget)
    half = run_name(env, "dual-coin", 0)  # killed mid-way: CSV written, no JSON
    (tmp_path / "runs" / f"{half}.csv").write_text("env_step,episode_return\n")
    plan = plan_sweep(tmp_path, [env], ["egreedy", "dual-coin"], [0, 1])
    assert plan.done == [done]
    assert [j["name"] for j in plan.todo] == [
        half,
        run_name(env, "egreedy", 1),
        run_name(env, "dual-coin", 1),
    ]


def test_plan_order_is_seed_major_then_env_then_strategy(tmp_path):
    plan = plan_sweep(tmp_path, ["CartPole-v1", "Acrobot-v1"], ["egreedy", "dual-coin"], [3, 1])
    keys = [(j["settings"]["seed"], j["settings"]["env_id"], j["strategy"]) for j in plan.todo]
    assert keys == [
        (3, "CartPole-v1", "egreedy"),
        (3, "CartPole-v1", "dual-coin"),
        (3, "Acrobot-v1", "egreedy"),
        (3, "Acrobot-v1", "dual-coin"),
        (1, "CartPole-v1", "egreedy"),
        (1, "CartPole-v1", "dual-coin"),
        (1, "Acrobot-v1", "egreedy"),
        (1, "Acrobot-v1", "dual-coin"),
    ]


def test_finished_run_with_other_settings_is_refused(tmp_path):
    _finish(tmp_path, "CartPole-v1", "egreedy", 0, 25_000, total_steps=25_000)
    with pytest.raises(SuiteError, match=r"other settings.*total_steps"):
        plan_sweep(tmp_path, ["CartPole-v1"], ["egreedy"], [0])
    # the same budget, asked for with a scale, is accepted and recorded
    plan = plan_sweep(tmp_path, ["CartPole-v1"], ["egreedy"], [0], budget_scale=0.5)
    assert plan.done and not plan.todo
    plan = plan_sweep(tmp_path, ["Acrobot-v1"], ["egreedy"], [0], budget_scale=0.5)
    assert plan.todo[0]["suite"]["budget_scale"] == 0.5
    assert plan.todo[0]["settings"]["total_steps"] == 25_000
    assert plan.todo[0]["settings"]["eval_every"] == 1248  # 25_000 / 20, a multiple of 4


def test_two_sweeps_never_write_one_folder(tmp_path):
    import subprocess
    import sys

    lock = tmp_path / "runs" / ".sweep.lock"
    lock.parent.mkdir(parents=True)
    lock.write_text(str(os.getppid()))  # a live process holds it
    with pytest.raises(SuiteError, match="another sweep"), suite._SweepLock(lock):
        pass
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    lock.write_text(gone.stdout.decode().strip())  # left by a killed sweep: taken over
    with suite._SweepLock(lock):
        assert lock.read_text() == str(os.getpid())
    assert not lock.exists()


def test_budgets_scale_and_override():
    b = suite.budgets(["CartPole-v1", "MountainCar-v0"], scale=0.1, overrides={"CartPole-v1": 999})
    assert b == {"CartPole-v1": 1000, "MountainCar-v0": 10_000}  # multiples of frames_per_batch
    with pytest.raises(SuiteError, match="valid: CartPole-v1"):
        suite.budgets(["CartPole-v1"], overrides={"CartPole": 10})
    with pytest.raises(SuiteError, match="positive"):
        suite.budgets(["CartPole-v1"], scale=0.0)


def test_same_config_for_every_strategy_of_an_env():
    """Only the strategy's own fields differ between the strategies of one env."""
    env = "LunarLander-v3"
    base = {k: v for k, v in job_settings(env, "egreedy", 0, 1000).items() if k != "strategy"}
    for name, fields in STRATEGIES.items():
        s = job_settings(env, name, 0, 1000)
        assert {k: v for k, v in s.items() if k not in fields} == base


# ------------------------------------------------------------------ bad input
def test_unknown_names_list_the_valid_ones(tmp_path, capsys):
    with pytest.raises(SuiteError, match=r"unknown env.*valid: CartPole-v1, Acrobot-v1"):
        plan_sweep(tmp_path, ["CartPole"], ["egreedy"], [0])
    with pytest.raises(SuiteError, match="valid: egreedy, boltzmann"):
        plan_sweep(tmp_path, ["CartPole-v1"], ["coin"], [0])
    assert suite.main(["run", "--envs", "Pong-v5", "--out", str(tmp_path)]) == 2
    assert "valid:" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # nothing started


def test_missing_extra_says_what_to_install(monkeypatch):
    monkeypatch.setitem(suite.ENVS, "NoSuchEnv-v0", {**ENVS["LunarLander-v3"]})
    with pytest.raises(SuiteError, match="pip install box2d"):
        suite.check_env("NoSuchEnv-v0")


def test_cli_bench_forwards_exit_codes(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:  # argparse's own --help
        suite.main(["--help"])
    assert stop.value.code == 0
    assert cli_main(["bench", "--help"]) == 0
    assert "summary" in capsys.readouterr().out
    assert cli_main(["bench", "run", "--strategies", "nope", "--out", str(tmp_path)]) == 2
    assert cli_main(["bench", "run", "--seeds", "x"]) == 2
    assert cli_main(["bench", "summary", "--out", str(tmp_path / "empty")]) == 2  # no runs
    assert cli_main(["bench"]) == 2


# ------------------------------------------------------------------ claim criterion
def test_claim_more_sample_efficient():
    base = {"egreedy": [10.0, 11.0, 12.0], "boltzmann": [5.0, 6.0, 7.0]}
    res = claim_verdict("more", [20.0, 21.0, 22.0], base, margin=1.0)
    assert res.verdict == "reproduced"
    assert all(lo > 0 for _, lo, _ in res.comparisons.values())
    assert res.comparisons["egreedy"][0] == pytest.approx(10.0)
    # better than boltzmann but overlapping egreedy: not reproduced, and says why
    res = claim_verdict("more", [9.0, 12.0, 15.0], base, margin=1.0)
    assert res.verdict == "not reproduced" and "egreedy" in res.detail
    assert "boltzmann" not in res.detail


def test_claim_on_par_uses_an_equivalence_margin_around_the_best_baseline():
    base = {"egreedy": [100.0, 101.0, 99.0], "boltzmann": [0.0, 1.0, 2.0]}
    same = [100.5, 99.5, 100.0]
    assert claim_verdict("par", same, base, margin=5.0).verdict == "reproduced"
    assert claim_verdict("par", same, base, margin=5.0).reference == "egreedy"
    # a noisy COIN whose CI merely contains 0 is not "on par" with a tight margin
    noisy = [80.0, 120.0, 100.0]
    assert claim_verdict("par", noisy, base, margin=5.0).verdict == "not reproduced"
    # clearly worse than the best baseline
    assert claim_verdict("par", [50.0, 51.0, 52.0], base, margin=5.0).verdict == "not reproduced"


def test_claim_needs_enough_seeds():
    base = {"egreedy": [1.0, 2.0, 3.0], "boltzmann": [1.0, 2.0]}
    res = claim_verdict("more", [9.0, 9.5, 10.0], base, margin=1.0)
    assert res.verdict == "not enough runs" and "boltzmann" in res.detail
    res = claim_verdict("par", [9.0, float("nan")], {"egreedy": [1.0, 2.0, 3.0]}, margin=1.0)
    assert res.verdict == "not enough runs" and "COIN" in res.detail
    with pytest.raises(ValueError, match="'more' or 'par'"):
        claim_verdict("better", [1.0], {"egreedy": [1.0]}, margin=1.0)


# ------------------------------------------------------------------ normalised IQM
def test_normalisation_uses_random_and_threshold():
    assert normalise("CartPole-v1", ENVS["CartPole-v1"]["threshold"]) == pytest.approx(1.0)
    assert normalise("CartPole-v1", ENVS["CartPole-v1"]["random"]) == pytest.approx(0.0)
    assert normalise("MountainCar-v0", -155.0) == pytest.approx(0.5)  # (-155 + 200) / 90


def test_stratified_iqm_on_crafted_numbers():
    # pooled [0, 1, 2, 3, 4, 5, 6, 100]: IQM = mean of the middle four = 3.5
    est, lo, hi = stratified_iqm_ci({"a": [0.0, 1.0, 2.0, 3.0], "b": [4.0, 5.0, 6.0, 100.0]})
    assert est == pytest.approx(3.5) == iqm([0, 1, 2, 3, 4, 5, 6, 100])
    assert lo <= est <= hi
    # stratified: constant scores within each env leave nothing to resample
    est, lo, hi = stratified_iqm_ci({"a": [1.0] * 4, "b": [5.0] * 4})
    assert (est, lo, hi) == (3.0, 3.0, 3.0)
    # one run per env: no spread to estimate
    assert stratified_iqm_ci({"a": [2.0], "b": [4.0]}) == (3.0, 3.0, 3.0)
    assert all(math.isnan(x) for x in stratified_iqm_ci({"a": [float("nan")]}))


def test_vectorised_iqm_matches_analysis_iqm():
    x = torch.randn(50, 7, dtype=torch.float64)
    got = suite._iqm_rows(x)
    want = torch.tensor([iqm(row.tolist()) for row in x], dtype=torch.float64)
    torch.testing.assert_close(got, want)


def test_bootstrap_diff_ci():
    est, lo, hi = suite.bootstrap_diff_ci([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert est == 0.0 and lo < 0 < hi
    assert all(math.isnan(v) for v in suite.bootstrap_diff_ci([], [1.0]))


def test_coin_jobs_carry_the_package_default_weight_and_old_runs_are_refused(tmp_path):
    """A dual-COIN run finished before ``other_actions_weight`` existed had weight 1: the
    planner refuses it for a job of the current default, and still accepts old baselines."""
    from torchrl_coin.training import DQNConfig

    assert DQNConfig().other_actions_weight == suite.COIN_OTHER_ACTIONS_WEIGHT
    for name in ("dual-coin", "dual-coin-plain", "dual-coin-double-n3", "dual-coin-per"):
        assert (
            suite.ALL_STRATEGIES[name]["other_actions_weight"] == DQNConfig().other_actions_weight
        )
    for strategy in ("egreedy", "dual-coin"):
        _finish(tmp_path, "CartPole-v1", strategy, 0, 50_000)
        meta = tmp_path / "runs" / f"CartPole-v1__{strategy}__0.json"
        data = json.loads(meta.read_text())
        data["settings"].pop("other_actions_weight", None)  # as written before the field
        meta.write_text(json.dumps(data))
    assert plan_sweep(tmp_path, ["CartPole-v1"], ["egreedy"], [0]).done
    with pytest.raises(SuiteError, match=r"other_actions_weight: 1.0 there, 0.3 now"):
        plan_sweep(tmp_path, ["CartPole-v1"], ["dual-coin"], [0])
