"""The six-domain confirmation's verdict (benchmarks/coin_confirm.py) on crafted runs."""

from __future__ import annotations

import coin_confirm

from coinbench.protocol import ENVS

SEEDS = range(5)


def _runs(strategy, auc_of, seeds=SEEDS, loss="dqn"):
    """One crafted run per env and seed, its AUC ``auc_of(env, seed)``."""
    return [
        {"env_id": env, "strategy": strategy, "loss": loss, "seed": s, "auc": auc_of(env, s)}
        for env in ENVS
        for s in seeds
    ]


def _scale(env, x):
    """A point ``x`` of the env's normalised range, in return units."""
    lo, hi = ENVS[env]["random"], ENVS[env]["threshold"]
    return lo + x * (hi - lo)


def _baselines(egreedy_at=0.5):
    runs = []
    for name, x in (
        ("egreedy", egreedy_at),
        ("boltzmann", 0.3),
        ("optimistic-norm", 0.2),
        ("reward-shift", 0.7),
        ("greedy", 0.0),
    ):
        runs += _runs(name, lambda e, s, x=x: _scale(e, x + 0.01 * s))
    return runs


def test_a_candidate_ahead_everywhere_meets_every_target(tmp_path):
    runs = _baselines() + _runs("coin-capped", lambda e, s: _scale(e, 0.9 + 0.01 * s))
    text = coin_confirm.verdict("coin-capped", "dqn", tmp_path, runs=runs)
    assert (tmp_path / "verdict_coin-capped.md").read_text() == text
    selection = text.split("## held-out seeds 5-9")[0]
    assert "on each env: 6 of 6 envs\n" in selection
    assert "ahead of `egreedy` on MountainCar-v0" in selection and ": 3 of 3" in selection
    assert "`reward-shift` 0.720): yes (0.920)" in selection
    assert "Candidate runs: 30 of 30." in selection
    assert "No run of the candidate yet." in text.split("## held-out seeds 5-9")[1]


def test_a_candidate_below_epsilon_greedy_on_one_env_is_named(tmp_path):
    worse = "LunarLander-v3"
    runs = _baselines() + _runs(
        "coin-capped", lambda e, s: _scale(e, (0.1 if e == worse else 0.9) + 0.01 * s)
    )
    text = coin_confirm.verdict("coin-capped", "dqn", tmp_path, runs=runs)
    assert f"on each env: 5 of 6 envs; {worse}: no\n" in text
    row = next(line for line in text.splitlines() if line.startswith(f"| {worse} |"))
    assert row.endswith("| no | - |")


def test_missing_envs_and_seeds_are_not_a_verdict(tmp_path):
    runs = _baselines() + [
        r
        for r in _runs("coin-capped", lambda e, s: _scale(e, 0.9), seeds=range(2))
        if r["env_id"] == "CartPole-v1"
    ]
    text = coin_confirm.verdict("coin-capped", "dqn", tmp_path, runs=runs)
    assert "Candidate runs: 2 of 30 (incomplete: not a verdict)." in text
    assert "; Acrobot-v1: no runs" in text
    assert "over the candidate's envs (1)" in text


def test_a_missing_baseline_is_named_not_counted_as_below(tmp_path):
    runs = [r for r in _baselines() if r["strategy"] != "greedy" or r["env_id"] == "CartPole-v1"]
    runs += _runs("coin-capped", lambda e, s: _scale(e, 0.9 + 0.01 * s))
    text = coin_confirm.verdict("coin-capped", "dqn", tmp_path, runs=runs)
    assert "on each env: 1 of 6 envs; not read against `greedy` (no runs) on Acrobot-v1, " in text
    row = next(line for line in text.splitlines() if line.startswith("| Acrobot-v1 |"))
    assert "| not below egreedy; no runs of greedy |" in row
    assert "| `greedy` / dqn | not ranked: runs in 1 of them | - |" in text
    # with no run of greedy anywhere, the target is read against egreedy only and says so
    runs = [r for r in runs if r["strategy"] != "greedy"]
    text = coin_confirm.verdict("coin-capped", "dqn", tmp_path, runs=runs)
    assert "0 of 6 envs; not read against `greedy` (no runs) on every env (there: not below" in text


def test_the_adoption_rule_reads_the_iqm_and_the_par_margin(tmp_path):
    """(a) passes for a candidate well above the previous default's IQM; (b) names an env
    where the candidate's mean AUC is below epsilon-greedy's by more than 0.1 of its range,
    and not one below it by less."""
    worse, near = "LunarLander-v3", "CartPole-v1"
    shift = {worse: -0.2, near: -0.05}
    runs = _baselines() + _runs(
        "coin-x", lambda e, s: _scale(e, 0.5 + shift.get(e, 0.3) + 0.01 * s)
    )
    text = coin_confirm.verdict("coin-x", "dqn", tmp_path, runs=runs).split("## held-out")[0]
    assert "- (a) normalised IQM CI lower end above 0.356: yes" in text
    gap = _scale(worse, 0.3) - _scale(worse, 0.5)
    assert f"by more than the par margin: no; {worse}: {gap:+.3f}\n" in text
    assert near not in text.split("(b)")[1]
    low = _baselines() + _runs("coin-x", lambda e, s: _scale(e, 0.2 + 0.01 * s))
    text = coin_confirm.verdict("coin-x", "dqn", tmp_path, runs=low).split("## held-out")[0]
    assert "- (a) normalised IQM CI lower end above 0.356: no" in text


def test_the_held_out_check_reads_the_iqm_upper_end_and_the_par_margin(tmp_path):
    """Seeds 5-9: the adoption is reverted if the candidate's IQM CI lies wholly below the
    previous default's upper end (0.356), or on some env it is below epsilon-greedy by more
    than the par margin; the selection's adoption lines are not printed there."""
    held = range(5, 10)
    worse = "Acrobot-v1"
    runs = _baselines() + [
        {**r, "seed": r["seed"] + 5} for r in _baselines() if r["strategy"] == "egreedy"
    ]
    runs += _runs("coin-x", lambda e, s: _scale(e, 0.9 + 0.01 * s))
    runs += _runs("coin-x", lambda e, s: _scale(e, 0.2 if e == worse else 0.9), seeds=held)
    text = coin_confirm.verdict("coin-x", "dqn", tmp_path, runs=runs).split("## held-out")[1]
    assert "- normalised IQM CI upper end below 0.356: no" in text
    gap = _scale(worse, 0.2) - _scale(worse, 0.52)
    assert f"by more than the par margin: yes; {worse}: {gap:+.3f}\n" in text
    assert "(a) normalised IQM CI lower end" not in text
    runs_low = [r for r in runs if not (r["strategy"] == "coin-x" and r["seed"] >= 5)]
    runs_low += _runs("coin-x", lambda e, s: _scale(e, 0.1), seeds=held)
    text = coin_confirm.verdict("coin-x", "dqn", tmp_path, runs=runs_low).split("## held-out")[1]
    assert "- normalised IQM CI upper end below 0.356: yes (0.100)" in text


def test_a_candidate_designed_after_seeds_5_9_is_held_out_on_10_14(tmp_path, monkeypatch):
    """A candidate listed in HELD_OUT_SEEDS is checked on its own held-out seeds: runs on
    seeds 5-9 are not read for it, runs on 10-14 are."""
    monkeypatch.setitem(coin_confirm.HELD_OUT_SEEDS, "coin-x", (10, 11, 12, 13, 14))
    runs = _baselines() + _runs("coin-x", lambda e, s: _scale(e, 0.9 + 0.01 * s))
    runs += _runs("coin-x", lambda e, s: _scale(e, 0.1), seeds=range(5, 10))
    text = coin_confirm.verdict("coin-x", "dqn", tmp_path, runs=runs)
    assert "## held-out seeds 10-14" in text and "## held-out seeds 5-9" not in text
    assert "No run of the candidate yet." in text.split("## held-out seeds 10-14")[1]
    late = [{**r, "seed": r["seed"] + 10} for r in _baselines() if r["strategy"] == "egreedy"]
    late += _runs("coin-x", lambda e, s: _scale(e, 0.1), seeds=range(10, 15))
    text = coin_confirm.verdict("coin-x", "dqn", tmp_path, runs=runs + late)
    assert "- normalised IQM CI upper end below 0.356: yes" in text.split("## held-out")[1]


def test_early_episodes_count_only_the_episodes_ended_by_the_horizon():
    ret, length, n = coin_confirm.early_episodes([100, 250, 400, 900], [-10, -20, 0, 5], 400)
    assert (ret, n) == (-10.0, 3)
    assert length == (100 + 150 + 150) / 3
    nan_ret, nan_len, none = coin_confirm.early_episodes([500], [1.0], 400)
    assert none == 0 and nan_ret != nan_ret and nan_len != nan_len


def test_a_later_window_counts_its_episodes_from_the_last_end_before_it():
    # episodes end at 100, 250, 400, 900: after step 250 two end, lasting 150 and 500 steps
    ret, length, n = coin_confirm.early_episodes(
        [100, 250, 400, 900], [-10, -20, 0, 5], 900, start=250
    )
    assert (ret, length, n) == (2.5, 325.0, 2)
    # a window that starts between two ends: the episode ending at 400 began at 250
    assert coin_confirm.early_episodes([100, 250, 400], [1, 2, 3], 400, start=300) == (3, 150, 1)


def test_the_early_table_names_a_missing_run_and_reads_each_seed():
    runs = [
        {
            "env_id": "LunarLander-v3",
            "strategy": "egreedy",
            "loss": "dqn",
            "seed": 0,
            "steps": [100, 300, 30_000],
            "returns": [-100.0, -50.0, 200.0],
        },
        {
            "env_id": "LunarLander-v3",
            "strategy": "egreedy",
            "loss": "all-action",
            "seed": 1,
            "steps": [100],
            "returns": [999.0],
        },
    ]
    table = coin_confirm.early("LunarLander-v3", ["egreedy"], "dqn", [0, 1], 25_000, runs=runs)
    assert "| `egreedy` | 0 | -75.0 | 150 | 2 |" in table
    assert "| `egreedy` | 1 | (no finished run) | | |" in table
    assert "999" not in table
    late = coin_confirm.early(
        "LunarLander-v3", ["egreedy"], "dqn", [0], 40_000, runs=runs, start=25_000
    )
    assert "env steps 25001 to 40000" in late
    assert "| `egreedy` | 0 | 200.0 | 29700 | 1 |" in late


def test_compare_gives_each_env_the_difference_and_names_a_missing_strategy():
    runs = _runs("a", lambda e, s: 2.0 + s) + _runs("b", lambda e, s: 1.0 + s)
    runs = [r for r in runs if not (r["strategy"] == "b" and r["env_id"] == "Acrobot-v1")]
    table = coin_confirm.compare("a", "b", "dqn", list(SEEDS), runs=runs)
    assert "| CartPole-v1 | +1.000 [" in table and "| 5 and 5 |" in table
    assert "| Acrobot-v1 | no runs of b | - |" in table
    # seeds neither has: both are named
    assert "| CartPole-v1 | no runs of a, b | - |" in coin_confirm.compare(
        "a", "b", "dqn", [9], runs=runs
    )


def _continual_runs(candidate_at, never_at, seeds=range(15, 20)):
    runs = []
    defaults_at, shift_at = (lambda e: 0.6), (lambda e: 0.7)
    for name, x in (
        ("coin-greedy-td-absorbing", candidate_at),
        ("coin-greedy-td-absorbing-never", never_at),
        ("package-defaults", defaults_at),
        ("reward-shift", shift_at),
    ):
        runs += _runs(name, lambda e, s, x=x: _scale(e, x(e) + 0.01 * s), seeds=seeds)
    return runs


def test_continual_rule_adopts_only_with_both_conditions(tmp_path):
    # level with the defaults and iterations worth 0.2 of the range on two envs: adopt
    gain = ("MountainCar-v0", "CartPole-v1")
    runs = _continual_runs(lambda e: 0.6, lambda e: 0.4 if e in gain else 0.6)
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    assert (tmp_path / "verdict_continual.md").read_text() == text
    assert "on at least 2 envs: yes (2: CartPole-v1, MountainCar-v0)" in text
    assert "**Adopt**" in text
    # the same gain but 0.1 below the defaults: not adopted, and the gap is named
    runs = _continual_runs(lambda e: 0.5, lambda e: 0.3 if e in gain else 0.5)
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    assert "by more than 0.03: no (" in text and "**Not adopted**" in text
    # iterations that change nothing: not adopted
    runs = _continual_runs(lambda e: 0.6, lambda e: 0.6)
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    assert "on at least 2 envs: no (0)" in text and "**Not adopted**" in text


def test_continual_rule_waits_for_every_run(tmp_path):
    runs = _continual_runs(lambda e: 0.9, lambda e: 0.1, seeds=range(15, 17))
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    assert "(incomplete: not a verdict)" in text and "Adopt" not in text


def test_continual_verdict_counts_each_arms_iterations(tmp_path):
    runs = _continual_runs(lambda e: 0.6, lambda e: 0.6)
    for r in runs:
        if r["strategy"] == "coin-greedy-td-absorbing" and r["env_id"] == "CartPole-v1":
            r["coin_iterations"] = {15: 0, 16: 2, 17: 3, 18: 0, 19: 7}[r["seed"]]
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    row = next(line for line in text.splitlines() if line.startswith("| CartPole-v1 | 2 ("))
    # the candidate: median 2 of (0, 0, 2, 3, 7), 3 runs with any; its twin and the defaults none
    assert row == "| CartPole-v1 | 2 (0-7), 3 of 5 | 0 (0-0), 0 of 5 | 0 (0-0), 0 of 5 |"


def test_continual_verdict_reports_an_arm_beside_the_rule(tmp_path):
    runs = _continual_runs(lambda e: 0.6, lambda e: 0.6)
    # without its runs the verdict has no such table, and the rule is judged all the same
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    assert "package-greedy" not in text and "**Not adopted**" in text
    runs += _runs("package-greedy", lambda e, s: _scale(e, 0.5 + 0.01 * s), seeds=[15, 16])
    text = coin_confirm.continual_verdict(tmp_path, runs=runs)
    assert "Beside the rule (reported, not judged): `package-greedy`." in text
    assert "(12 of 30 runs, incomplete)" in text
    # judged by the four arms only: the incomplete arm beside them changes no verdict
    assert "**Not adopted**" in text and "(incomplete: not a verdict)" not in text
    beside = text.split("Beside the rule")[1].splitlines()
    row = next(line for line in beside if line.startswith("| CartPole-v1 |"))
    # its two seeds against the defaults' five, and a difference with its CI
    assert row.count("(2) |") == 1 and row.count("(5) |") == 1 and " [" in row
