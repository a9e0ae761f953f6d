"""The six-domain DQN suite: quick mode end to end, the loss axis, resumability (runs from
before the loss axis included), claims per loss form, normalised IQM."""

from __future__ import annotations

import importlib.util
import json
import math
import os
from pathlib import Path

import pytest

from coinbench import claims as claims_mod
from coinbench import protocol as suite
from coinbench import runner, suite_cli
from coinbench.claims import claim_verdict, compare_value_family, judge_claims, loss_pairs
from coinbench.planner import _comparable, plan_sweep
from coinbench.protocol import (
    ENVS,
    LOSSES,
    STRATEGIES,
    SuiteError,
    job_settings,
    legacy_run_name,
    normalise,
    run_name,
)
from coinbench.stats import bootstrap_diff_ci, iqm, stratified_iqm_ci
from coinbench.summary import aggregate

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
_EXTRAS = {"box2d": "Box2D", "minigrid": "minigrid"}


def _available(env: str) -> bool:
    extra = ENVS[env]["extra"]
    return extra is None or importlib.util.find_spec(_EXTRAS[extra]) is not None


AVAILABLE = [e for e in ENVS if _available(e)]


# ------------------------------------------------------------------ quick mode
def _check_run_files(out, env, strategy, loss):
    name = run_name(env, strategy, loss, 0)
    for suffix in (".csv", "_eval.csv", ".json"):
        assert (out / "runs" / f"{name}{suffix}").is_file(), f"{name}{suffix}"
    meta = json.loads((out / "runs" / f"{name}.json").read_text())
    assert meta["settings"]["total_steps"] == suite.QUICK["budget"]
    assert meta["settings"]["loss"] == loss and meta["loss"] == loss
    assert meta["suite"]["quick"] is True
    assert meta["machine"]["torch_threads"] == 1


@pytest.mark.slow
def test_quick_mode_on_cartpole_writes_a_smoke_test_not_a_verdict(tmp_path, capsys):
    """``run --quick`` with both loss forms: every job writes CSV/eval/JSON; the summary names
    ``greedy`` per loss form and says "smoke test, not a verdict" instead of judging claims."""
    out = tmp_path / "quick"
    strategies = ["egreedy", "greedy", "dual-coin"]
    argv = ["run", "--quick", "--out", str(out), "--envs", "CartPole-v1"]
    code = suite_cli.main([*argv, "--strategies", *strategies])
    log = capsys.readouterr()
    assert code == 0, log.err[-3000:]
    assert "smoke test, not a verdict" in log.out
    for strategy in strategies:
        for loss in LOSSES:
            _check_run_files(out, "CartPole-v1", strategy, loss)
    rows = (out / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("env,strategy,loss,")
    cells = {tuple(r.split(",")[1:3]) for r in rows[1:]}
    assert cells == {(s, x) for s in strategies for x in LOSSES}
    assert not (out / "claims.csv").exists()
    assert "Not judged: smoke test, not a verdict." in (out / "summary.md").read_text()
    assert (out / "aggregate.png").is_file() and (out / "CartPole-v1.png").is_file()

    # resume: everything is finished, nothing is trained again
    finished, failed = runner.run_sweep(
        out, ["CartPole-v1"], strategies, [0], quick=True, log=lambda *_: None
    )
    assert not failed and len(finished) == len(strategies) * len(LOSSES)
    assert not list((out / "runs").glob("*.ckpt"))


def _write_finished(out, env, strategy, loss, seed, value, *, quick):
    """A finished run's three files, as :func:`coinbench.runner.run_one` writes them."""
    from torchrl_coin.results import write_episode_csv, write_json

    name = run_name(env, strategy, loss, seed)
    runs = out / "runs"
    steps = list(range(100, 1001, 100))
    write_episode_csv(runs / f"{name}.csv", steps, [float(value)] * len(steps))
    write_episode_csv(runs / f"{name}_eval.csv", [1000], [float(value)], value_column="eval_return")
    settings = job_settings(env, strategy, seed, 1000, loss=loss, quick=quick)
    write_json(
        runs / f"{name}.json",
        {
            "name": name,
            "env_id": env,
            "strategy": strategy,
            "loss": loss,
            "seed": seed,
            "settings": _comparable(settings),
            "suite": {"quick": quick, "budget_scale": 1.0},
            "coin_iterations": 0,
            "final_offset": 0.0,
            "steps_per_s": 100.0,
            "wall_time_s": 1.0,
        },
    )


@pytest.mark.parametrize("quick", [True, False])
def test_summary_of_a_folder_judges_claims_only_for_full_runs(tmp_path, quick):
    from coinbench.summary import write_summary

    env = "MountainCar-v0"
    for seed in range(3):
        for strategy in ("egreedy", "boltzmann", "optimistic-norm", "greedy"):
            _write_finished(tmp_path, env, strategy, "dqn", seed, -200 + seed, quick=quick)
        _write_finished(tmp_path, env, "dual-coin", "dqn", seed, -120 + seed, quick=quick)
    written = write_summary(tmp_path, plots=False)
    rows = (tmp_path / "summary.csv").read_text().splitlines()
    assert any(r.startswith(f"{env},greedy,dqn,3,") for r in rows)
    text = (tmp_path / "summary.md").read_text()
    if quick:
        assert "claims.csv" not in written and not (tmp_path / "claims.csv").exists()
        assert "Not judged: smoke test, not a verdict." in text
    else:
        claims = (tmp_path / "claims.csv").read_text()
        assert (
            "MountainCar-v0,more sample-efficient,dual-coin,dqn,dqn,same loss,reproduced" in claims
        )
        assert "smoke test" not in text


@pytest.mark.slow
def test_quick_mode_trains_every_job_of_every_env(tmp_path, capsys):
    out = tmp_path / "quick"
    code = suite_cli.main(["run", "--quick", "--out", str(out), "--envs", *AVAILABLE])
    assert code == 0, capsys.readouterr().err[-3000:]
    for env in AVAILABLE:
        for strategy in STRATEGIES:
            for loss in LOSSES:
                _check_run_files(out, env, strategy, loss)
        assert (out / f"{env}.png").is_file()


@pytest.mark.slow
def test_quick_mode_value_family_writes_its_comparison(tmp_path, capsys):
    """The value-family variants train in quick mode; a value-family folder gets the
    with/without COIN table and plot instead of the paper's claims."""
    out = tmp_path / "family"
    strategies = ["egreedy", "dual-coin", *suite.VALUE_FAMILY]
    code = suite_cli.main(
        [
            "run",
            "--quick",
            "--out",
            str(out),
            "--envs",
            "CartPole-v1",
            "--losses",
            "dqn",
            "--strategies",
            *strategies,
        ]
    )
    assert code == 0, capsys.readouterr().err[-3000:]
    for strategy in strategies:
        meta = json.loads(
            (out / "runs" / f"{run_name('CartPole-v1', strategy, 'dqn', 0)}.json").read_text()
        )
        assert meta["strategy"] == strategy
    for name in ("summary.md", "value_family.csv", "CartPole-v1_value_family.png"):
        assert (out / name).is_file(), name
    assert not (out / "claims.csv").exists()
    text = (out / "summary.md").read_text()
    assert "COIN within each value-based variant" in text
    assert "No finished run yet" in text  # the all-action half of the grid was not asked for
    rows = (out / "value_family.csv").read_text().splitlines()
    assert len(rows) == 1 + len(suite.VALUE_FAMILY_PAIRS)
    assert all("not enough runs" in r for r in rows[1:])  # one seed


def _fake_run(env, strategy, seed, value, budget=1000, loss=None):
    steps = list(range(100, budget + 1, 100))
    loss = loss or suite.default_loss(strategy)
    return {
        "env_id": env,
        "strategy": strategy,
        "loss": loss,
        "seed": seed,
        "settings": {"total_steps": budget, "loss": loss},
        "steps": steps,
        "returns": [float(value)] * len(steps),
        "eval_steps": [],
        "eval_returns": [],
    }


def test_value_family_comparison_on_crafted_runs():
    env = "CartPole-v1"
    runs = [_fake_run(env, "egreedy", s, 10 + s, loss="dqn") for s in range(3)]
    runs += [_fake_run(env, "dual-coin", s, 30 + s, loss="dqn") for s in range(3)]
    runs += [_fake_run(env, "egreedy-per", s, 50 + s, loss="dqn") for s in range(3)]
    runs += [_fake_run(env, "dual-coin-per", s, 20 + s, loss="dqn") for s in range(3)]
    runs += [_fake_run(env, "egreedy-double-n3", s, 10 + 5 * s, loss="dqn") for s in range(3)]
    runs += [_fake_run(env, "dual-coin-double-n3", s, 12 - s, loss="dqn") for s in range(2)]
    rows = {r["variant"]: r for r in compare_value_family(runs)}
    assert rows["vanilla DQN"]["effect"] == "COIN better"
    assert rows["vanilla DQN"]["auc_diff"] == pytest.approx(20.0)
    assert rows["vanilla DQN"]["final_diff"] == pytest.approx(20.0)
    assert rows["vanilla DQN"]["protocol"] == "same loss"
    assert rows["prioritized replay"]["effect"] == "COIN worse"
    assert rows["prioritized replay"]["auc_diff_hi"] < 0
    assert rows["Double DQN + 3-step"]["effect"] == "not enough runs"  # 2 seeds with COIN
    # a six-domain folder (no value-family runs) gets no comparison
    assert compare_value_family(runs[:6]) == []
    # COIN runs of another loss form only: compared across forms, and labelled so
    mixed = [dict(r, loss="all-action") if r["strategy"].startswith("dual") else r for r in runs]
    rows = {r["variant"]: r for r in compare_value_family(mixed)}
    assert rows["vanilla DQN"]["protocol"].startswith("mixed losses")
    assert (rows["vanilla DQN"]["loss_without"], rows["vanilla DQN"]["loss_with"]) == (
        "dqn",
        "all-action",
    )


def test_quick_mode_covers_all_six_envs():
    """CI must have the extras for the two MiniGrid envs and LunarLander."""
    missing = [e for e in ENVS if not _available(e)]
    if missing:
        needs = ", ".join(f"{e} ({ENVS[e]['extra']})" for e in missing)
        pytest.skip(f"not installed: {needs}")
    assert len(AVAILABLE) == 6


# ------------------------------------------------------------------ resumability
def _finish(out, env, strategy, seed, budget, loss="dqn", name=None, **settings_overrides):
    """Writes a run's files as a finished run would (only what the planner reads)."""
    name = name or run_name(env, strategy, loss, seed)
    settings = _comparable(job_settings(env, strategy, seed, budget, loss=loss))
    settings.update(settings_overrides)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    (runs / f"{name}.csv").write_text("env_step,episode_return\n10,1.0\n")
    (runs / f"{name}.json").write_text(json.dumps({"settings": settings}))
    return name


def test_plan_skips_finished_runs_and_redoes_half_written_ones(tmp_path):
    env, budget = "CartPole-v1", ENVS["CartPole-v1"]["budget"]
    done = _finish(tmp_path, env, "egreedy", 0, budget)
    half = run_name(env, "dual-coin", "dqn", 0)  # killed mid-way: CSV written, no JSON
    (tmp_path / "runs" / f"{half}.csv").write_text("env_step,episode_return\n")
    plan = plan_sweep(tmp_path, [env], ["egreedy", "dual-coin"], [0, 1], losses=["dqn"])
    assert plan.done == [done]
    assert [j["name"] for j in plan.todo] == [
        half,
        run_name(env, "egreedy", "dqn", 1),
        run_name(env, "dual-coin", "dqn", 1),
    ]


def test_plan_order_is_seed_major_then_env_then_strategy_then_loss(tmp_path):
    plan = plan_sweep(tmp_path, ["CartPole-v1", "Acrobot-v1"], ["egreedy", "greedy"], [3, 1])
    keys = [
        (j["settings"]["seed"], j["settings"]["env_id"], j["strategy"], j["loss"])
        for j in plan.todo
    ]
    assert keys == [
        (seed, env, strategy, loss)
        for seed in (3, 1)
        for env in ("CartPole-v1", "Acrobot-v1")
        for strategy in ("egreedy", "greedy")
        for loss in ("dqn", "all-action")
    ]
    names = {j["name"] for j in plan.todo}
    assert "CartPole-v1__greedy__all-action__3" in names and len(names) == len(keys)


def test_loss_axis_sets_the_loss_and_only_the_loss(tmp_path):
    dqn = job_settings("Acrobot-v1", "greedy", 0, 1000, loss="dqn")
    aa = job_settings("Acrobot-v1", "greedy", 0, 1000, loss="all-action")
    assert dqn["strategy"] == "greedy" and dqn["loss"] == "dqn"
    assert aa["loss"] == "all-action" and aa["other_actions_weight"] == 0.3
    assert {k for k in aa if aa[k] != dqn.get(k)} == {"loss", "other_actions_weight"}
    suite.make_config(aa)  # the recipe takes the greedy strategy with either loss
    with pytest.raises(SuiteError, match="unknown loss 'huber'"):
        job_settings("Acrobot-v1", "greedy", 0, 1000, loss="huber")
    with pytest.raises(SuiteError, match="valid: dqn, all-action"):
        plan_sweep(tmp_path, ["Acrobot-v1"], ["greedy"], [0], losses=["auto"])


def test_runs_from_before_the_loss_axis_count_for_the_loss_they_recorded(tmp_path):
    """A run named ``<env>__<strategy>__<seed>`` is the job of the loss its settings record
    (the recipe's "auto": all-action for dual-COIN); the other loss form is still to do."""
    env, budget = "CartPole-v1", ENVS["CartPole-v1"]["budget"]
    coin = _finish(
        tmp_path,
        env,
        "dual-coin",
        0,
        budget,
        loss="all-action",
        name=legacy_run_name(env, "dual-coin", 0),
    )
    base = _finish(
        tmp_path,
        env,
        "egreedy",
        0,
        budget,
        loss="dqn",
        name=legacy_run_name(env, "egreedy", 0),
        other_actions_weight=1.0,
    )
    plan = plan_sweep(tmp_path, [env], ["egreedy", "dual-coin"], [0])
    assert sorted(plan.done) == sorted([coin, base])
    assert [(j["strategy"], j["loss"]) for j in plan.todo] == [
        ("egreedy", "all-action"),
        ("dual-coin", "dqn"),
    ]
    # a legacy run with other settings is still refused
    _finish(
        tmp_path, "Acrobot-v1", "egreedy", 0, 123, name=legacy_run_name("Acrobot-v1", "egreedy", 0)
    )
    with pytest.raises(SuiteError, match=r"other settings.*total_steps"):
        plan_sweep(tmp_path, ["Acrobot-v1"], ["egreedy"], [0], losses=["dqn"])


@pytest.mark.skipif(
    not (RESULTS / "dqn_suite").is_dir(),
    reason="the committed results are in the repository, not in the source distribution",
)
def test_committed_suite_runs_map_onto_the_grid_without_a_rerun():
    folder = RESULTS / "dqn_suite"
    plan = plan_sweep(folder, list(ENVS), list(STRATEGIES), [0, 1, 2, 3, 4])
    assert len(plan.done) == 180
    done = {(j["strategy"], j["loss"]) for j in plan.jobs if j not in plan.todo}
    assert done == {
        *((s, "dqn") for s in ("egreedy", "boltzmann", "optimistic-norm", "reward-shift")),
        ("dual-coin", "all-action"),
        ("dual-coin-plain", "all-action"),
    }
    assert {j["strategy"] for j in plan.todo if j["strategy"] == "greedy"} == {"greedy"}


def test_finished_run_with_other_settings_is_refused(tmp_path):
    _finish(tmp_path, "CartPole-v1", "egreedy", 0, 25_000, total_steps=25_000)
    with pytest.raises(SuiteError, match=r"other settings.*total_steps"):
        plan_sweep(tmp_path, ["CartPole-v1"], ["egreedy"], [0], losses=["dqn"])
    # the same budget, asked for with a scale, is accepted and recorded
    plan = plan_sweep(tmp_path, ["CartPole-v1"], ["egreedy"], [0], losses=["dqn"], budget_scale=0.5)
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
    with pytest.raises(SuiteError, match="another sweep"), runner._SweepLock(lock):
        pass
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True
    )
    lock.write_text(gone.stdout.decode().strip())  # left by a killed sweep: taken over
    with runner._SweepLock(lock):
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
    """Only the strategy's own fields differ between the strategies of one env and loss."""
    env = "LunarLander-v3"
    for loss in LOSSES:
        base = job_settings(env, "egreedy", 0, 1000, loss=loss)
        base = {k: v for k, v in base.items() if k != "strategy"}
        for name, fields in STRATEGIES.items():
            s = job_settings(env, name, 0, 1000, loss=loss)
            assert {k: v for k, v in s.items() if k not in fields} == base


# ------------------------------------------------------------------ bad input
def test_unknown_names_list_the_valid_ones(tmp_path, capsys):
    with pytest.raises(SuiteError, match=r"unknown env.*valid: CartPole-v1, Acrobot-v1"):
        plan_sweep(tmp_path, ["CartPole"], ["egreedy"], [0])
    with pytest.raises(SuiteError, match="valid: egreedy, boltzmann"):
        plan_sweep(tmp_path, ["CartPole-v1"], ["coin"], [0])
    assert suite_cli.main(["run", "--envs", "Pong-v5", "--out", str(tmp_path)]) == 2
    assert "valid:" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # nothing started


def test_missing_extra_says_what_to_install(monkeypatch):
    monkeypatch.setitem(suite.ENVS, "NoSuchEnv-v0", {**ENVS["LunarLander-v3"]})
    with pytest.raises(SuiteError, match="pip install box2d"):
        suite.check_env("NoSuchEnv-v0")


def test_suite_command_line_exit_codes(tmp_path, capsys):
    assert suite_cli.main(["--help"], prog="python benchmarks/dqn_suite.py") == 0
    assert "usage: python benchmarks/dqn_suite.py" in capsys.readouterr().out
    assert suite_cli.main(["run", "--strategies", "nope", "--out", str(tmp_path)]) == 2
    assert suite_cli.main(["run", "--seeds", "x"]) == 2
    assert suite_cli.main(["summary", "--out", str(tmp_path / "empty")]) == 2  # no runs
    assert suite_cli.main(["summary"]) == 2  # --out is required
    assert suite_cli.main([]) == 2
    assert not (tmp_path / "empty").exists()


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


# ------------------------------------------------------------------ claims per loss form
def test_claims_compare_within_a_loss_form_and_label_mixed_ones():
    env = "MountainCar-v0"
    runs = []
    for b in ("egreedy", "boltzmann", "optimistic-norm"):
        runs += [_fake_run(env, b, s, -200 + s, loss="dqn") for s in range(3)]
    runs += [_fake_run(env, "dual-coin", s, -150 + s, loss="all-action") for s in range(3)]
    rows = [r for r in judge_claims(runs) if r["env"] == env and r["coin_variant"] == "dual-coin"]
    assert [(r["loss"], r["baseline_loss"]) for r in rows] == [("all-action", "dqn")]
    assert rows[0]["protocol"].startswith("mixed losses") and rows[0]["verdict"] == "reproduced"
    # baselines of COIN's own loss form: the fair comparison only, and greedy beside it
    for b in ("egreedy", "boltzmann", "optimistic-norm", "greedy"):
        runs += [_fake_run(env, b, s, -140 + s, loss="all-action") for s in range(3)]
    rows = [r for r in judge_claims(runs) if r["env"] == env and r["coin_variant"] == "dual-coin"]
    assert [(r["loss"], r["baseline_loss"], r["protocol"]) for r in rows] == [
        ("all-action", "all-action", "same loss")
    ]
    assert rows[0]["verdict"] == "not reproduced"
    assert rows[0]["vs_greedy"].startswith("(n=3): -10.0")


def test_loss_pairs():
    assert loss_pairs([], ["dqn"]) == [("dqn", "dqn")]
    assert loss_pairs(["all-action", "dqn"], ["dqn"]) == [("dqn", "dqn"), ("all-action", "dqn")]
    assert claims_mod.loss_pairs(["dqn"], []) == [("dqn", "dqn")]


def test_aggregate_per_loss_form():
    runs = []
    for env in ("CartPole-v1", "Acrobot-v1"):
        runs += [_fake_run(env, "egreedy", s, ENVS[env]["threshold"], loss="dqn") for s in range(2)]
        runs += [_fake_run(env, "greedy", s, ENVS[env]["random"], loss="dqn") for s in range(2)]
    runs += [_fake_run("CartPole-v1", "greedy", 0, 25.0, loss="all-action")]
    rows, envs = aggregate(runs)
    got = {(r["strategy"], r["loss"]): (r["envs"], r["iqm_auc"]) for r in rows}
    assert got == {
        ("egreedy", "dqn"): (2, pytest.approx(1.0)),
        ("greedy", "dqn"): (2, pytest.approx(0.0)),
        ("greedy", "all-action"): (1, pytest.approx(0.0)),
    }
    assert envs == {"dqn": ["CartPole-v1", "Acrobot-v1"], "all-action": ["CartPole-v1"]}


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


def test_iqm_is_rliables():
    """rliable's IQM is scipy's 25% trimmed mean: [1, 2, 3, 10, 100] -> mean(2, 3, 10) = 5."""
    assert iqm([1.0, 2.0, 3.0, 10.0, 100.0]) == pytest.approx(5.0)
    assert iqm([1.0, 2.0, 3.0, 100.0]) == pytest.approx(2.5)
    assert iqm([4.0, float("nan"), 6.0]) == pytest.approx(5.0)
    assert math.isnan(iqm([]))


def test_bootstrap_diff_ci():
    est, lo, hi = bootstrap_diff_ci([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    assert est == 0.0 and lo < 0 < hi
    a, b = [0.3, 1.7, 2.2, 5.1, 4.4], [1.1, 0.2, 3.9, 2.5]
    assert bootstrap_diff_ci(a, b) == bootstrap_diff_ci(a, b)  # fixed seed: reproducible
    assert bootstrap_diff_ci(a, b, seed=1)[1:] != bootstrap_diff_ci(a, b)[1:]
    assert all(math.isnan(v) for v in bootstrap_diff_ci([], [1.0]))
    # a one-run side is held fixed: only the other side's spread is left
    assert bootstrap_diff_ci([5.0], [1.0, 1.0, 1.0]) == (4.0, 4.0, 4.0)


def test_all_action_jobs_carry_the_package_default_weight_and_old_runs_are_refused(tmp_path):
    """A run finished before ``other_actions_weight`` existed had weight 1: the planner
    refuses it for an all-action job of the current default, and accepts it for ``dqn``
    (DQNLoss never reads the weight)."""
    from torchrl_coin.training import DQNConfig

    assert DQNConfig().other_actions_weight == suite.COIN_OTHER_ACTIONS_WEIGHT
    assert LOSSES["all-action"]["other_actions_weight"] == DQNConfig().other_actions_weight
    for strategy, loss in (("egreedy", "dqn"), ("dual-coin", "all-action")):
        _finish(tmp_path, "CartPole-v1", strategy, 0, 50_000, loss=loss)
        meta = tmp_path / "runs" / f"{run_name('CartPole-v1', strategy, loss, 0)}.json"
        data = json.loads(meta.read_text())
        data["settings"].pop("other_actions_weight", None)  # as written before the field
        meta.write_text(json.dumps(data))
    assert plan_sweep(tmp_path, ["CartPole-v1"], ["egreedy"], [0], losses=["dqn"]).done
    with pytest.raises(SuiteError, match=r"other_actions_weight: 1.0 there, 0.3 now"):
        plan_sweep(tmp_path, ["CartPole-v1"], ["dual-coin"], [0], losses=["all-action"])
