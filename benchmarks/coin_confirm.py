"""The six-domain confirmation of a screened dual-COIN candidate, judged by a committed rule.

A candidate that passed ``benchmarks/coin_screen.py`` runs on the six-domain suite
(``benchmarks/dqn_suite.py``: same protocol, budgets and run files) with its screened loss
form, on the selection seeds 0-4 and then its held-out seeds (5-9, or 10-14 for a candidate
designed after reading 5-9: :data:`HELD_OUT_SEEDS`); its baselines with the
same loss are read from the suite's committed runs (``benchmarks/results/dqn_suite/runs``)
and from this folder (``greedy``). The rule and the targets are fixed in
``benchmarks/results/coin_confirm/README.md`` before the runs.

Usage (from the repository root, resumable: a finished run is never redone)::

    python benchmarks/coin_screen.py run --strategies coin-capped --losses dqn \\
        --seeds 0 1 2 3 4 --workers 2 --no-summary --out benchmarks/results/coin_confirm
    python benchmarks/coin_confirm.py verdict --candidate coin-capped --loss dqn

``verdict`` writes ``verdict_<candidate>.md`` next to the runs: per env, the candidate's mean AUC and
the 95% bootstrap CI of its difference from each baseline with the same loss, and the
normalised IQM AUC over the six envs of every strategy with that loss, for the selection
and the held-out seeds apart.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

#: the seed sets, reported apart
SELECTION_SEEDS: tuple[int, ...] = (0, 1, 2, 3, 4)
#: the held-out seeds of a candidate: 5-9, unless its design read those
#: (``benchmarks/results/coin_confirm/README.md`` says why for each entry)
HELD_OUT_SEEDS: dict[str, tuple[int, ...]] = {"coin-ending-egreedy": (10, 11, 12, 13, 14)}
DEFAULT_HELD_OUT: tuple[int, ...] = (5, 6, 7, 8, 9)


def seed_sets(candidate: str) -> dict[str, tuple[int, ...]]:
    """The candidate's seed sets, reported apart: the selection seeds, then its held-out ones.

    Examples:
        >>> list(seed_sets("coin-ending"))
        ['selection seeds 0-4', 'held-out seeds 5-9']
        >>> seed_sets("coin-ending-egreedy")["held-out seeds 10-14"]
        (10, 11, 12, 13, 14)
    """
    held = HELD_OUT_SEEDS.get(candidate, DEFAULT_HELD_OUT)
    return {
        "selection seeds 0-4": SELECTION_SEEDS,
        f"held-out seeds {held[0]}-{held[-1]}": held,
    }


#: the envs where the candidate must be ahead of epsilon-greedy (a target set for the default)
AHEAD_ENVS = ("MountainCar-v0", "MiniGrid-Empty-Random-6x6-v0", "MiniGrid-MultiRoom-N2-S4-v0")
#: the baselines the candidate must not fall below on any env (same loss)
FLOOR_BASELINES = ("egreedy", "greedy")
#: every strategy whose normalised IQM is ranked beside the candidate's (same loss)
RANKED = ("egreedy", "boltzmann", "optimistic-norm", "reward-shift", "greedy")
#: the adoption rule's (a): the upper end of the previous default's IQM CI
#: (``benchmarks/results/coin_confirm/README.md``), which the candidate's lower end must pass
PREVIOUS_DEFAULT_IQM_HIGH = 0.356

_HERE = Path(__file__).resolve().parent
DEFAULT_OUT = _HERE / "results" / "coin_confirm"
SUITE_RUNS = _HERE / "results" / "dqn_suite"


def _load(folders: Sequence[Path]) -> list[dict[str, Any]]:
    from coinbench.summary import load_runs, run_scores

    runs = []
    for folder in folders:
        if (folder / "runs").is_dir():
            for r in load_runs(folder):
                r["auc"] = run_scores(r)["auc"]
                runs.append(r)
    return runs


def _cell(
    runs: Sequence[Mapping[str, Any]], env: str, strategy: str, loss: str, seeds
) -> dict[int, Mapping[str, Any]]:
    """The runs of one cell by seed (a later folder's run of the same seed wins)."""
    return {
        int(r["seed"]): r
        for r in runs
        if r["env_id"] == env
        and r["strategy"] == strategy
        and r["loss"] == loss
        and int(r["seed"]) in seeds
    }


def _aucs(runs: Sequence[Mapping[str, Any]], env: str, strategy: str, loss: str, seeds) -> dict:
    """AUC per seed of one cell (a later folder's run of the same seed wins)."""
    return {s: float(r["auc"]) for s, r in _cell(runs, env, strategy, loss, seeds).items()}


def _mean_cell(aucs: Mapping[int, float]) -> str:
    """A table cell: the mean AUC and how many seeds it is over."""
    return f"{sum(aucs.values()) / len(aucs):.3f} ({len(aucs)})" if aucs else "- (0)"


def _diff_ci(a: Mapping[int, float], b: Mapping[int, float]) -> tuple[float, float, float]:
    """Mean of ``a`` minus mean of ``b`` and its 95% bootstrap CI (seeds resampled within each)."""
    from coinbench.stats import bootstrap_diff_ci

    return bootstrap_diff_ci(list(a.values()), list(b.values()))


def verdict(
    candidate: str,
    loss: str,
    out: Path = DEFAULT_OUT,
    runs: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """The rule's tables and verdicts as markdown (also written to ``out/verdict_<candidate>.md``).

    ``runs``: finished runs with their ``"auc"`` (default: those of the suite's folder and
    of ``out``, :func:`_load`)."""
    import coin_screen

    from coinbench.protocol import ENVS, PAR_MARGIN, normalise
    from coinbench.stats import bootstrap_ci, stratified_iqm_ci

    coin_screen._register()
    if runs is None:
        runs = _load([SUITE_RUNS, out])
    lines = [
        f"# `{candidate}` / {loss} on the six-domain suite",
        "",
        "Generated by `python benchmarks/coin_confirm.py verdict "
        f"--candidate {candidate} --loss {loss}` from the runs in this folder and the "
        "suite's (`benchmarks/results/dqn_suite/runs`). AUC: the suite's (mean over env "
        "steps of the training return); CIs: 95% percentile bootstrap, 2,000 resamples.",
    ]
    for title, seeds in seed_sets(candidate).items():
        cand = {e: _aucs(runs, e, candidate, loss, seeds) for e in ENVS}
        if not any(cand.values()):
            lines += ["", f"## {title}", "", "No run of the candidate yet."]
            continue
        lines += [
            "",
            f"## {title}",
            "",
            "| env | seeds | AUC [95% CI] | minus egreedy [95% CI] | minus greedy [95% CI] "
            "| not below both | ahead of egreedy |",
            "|---|---|---|---|---|---|---|",
        ]
        status: dict[str, str] = {}  # env -> "yes", "no" or what is read and what is missing
        unread: dict[str, list[str]] = {}  # env -> the floor baselines without runs there
        ahead: dict[str, bool] = {}
        par_breaks: dict[str, float] = {}  # env -> mean AUC minus egreedy's, below the margin
        for env in ENVS:
            c = cand[env]
            if not c:
                lines.append(f"| {env} | 0 | - | - | - | - | - |")
                continue
            est, lo, hi = bootstrap_ci(list(c.values()))
            cells, below, missing = [], False, []
            for base in FLOOR_BASELINES:
                b = _aucs(runs, env, base, loss, seeds)
                if not b:
                    cells.append("no runs")
                    missing.append(base)
                    continue
                d, dlo, dhi = _diff_ci(c, b)
                cells.append(f"{d:+.3f} [{dlo:+.3f}, {dhi:+.3f}] (n={len(b)})")
                below = below or dhi < 0
                if base == "egreedy":
                    if env in AHEAD_ENVS:
                        ahead[env] = dlo > 0
                    # d: the mean AUC minus egreedy's (bootstrap_diff_ci's estimate)
                    if d < -PAR_MARGIN * (ENVS[env]["threshold"] - ENVS[env]["random"]):
                        par_breaks[env] = d
            if missing:
                unread[env] = missing
            status[env] = _floor_status(below, missing)
            lines.append(
                f"| {env} | {len(c)} | {est:.3f} [{lo:.3f}, {hi:.3f}] | {cells[0]} | {cells[1]} "
                f"| {status[env]} | "
                + ("yes" if ahead.get(env) else "no" if env in ahead else "-")
                + " |"
            )
        # the IQM over the envs the candidate has runs in; a strategy without runs in all
        # of them is listed, not ranked
        envs = [e for e in ENVS if cand[e]]
        lines += ["", f"Normalised IQM AUC over the candidate's envs ({len(envs)}):", ""]
        lines += ["| strategy / loss | IQM [95% CI] | runs |", "|---|---|---|"]
        iqms = {}
        for strategy in (candidate, *RANKED):
            per_env = {e: _aucs(runs, e, strategy, loss, seeds) for e in envs}
            have = sum(bool(v) for v in per_env.values())
            if have < len(envs):
                lines.append(f"| `{strategy}` / {loss} | not ranked: runs in {have} of them | - |")
                continue
            scores = {e: [normalise(e, v) for v in per_env[e].values()] for e in envs}
            iqms[strategy] = i = stratified_iqm_ci(scores)
            n = sum(len(v) for v in scores.values())
            lines.append(f"| `{strategy}` / {loss} | {i[0]:.3f} [{i[1]:.3f}, {i[2]:.3f}] | {n} |")
        others = [s for s in iqms if s != candidate]
        best = max(others, key=lambda s: iqms[s][0]) if others else None
        complete = len(envs) == len(ENVS) and all(len(cand[e]) == len(seeds) for e in ENVS)
        below_envs = [e for e, v in status.items() if v == "no"]
        partly = [e for e in unread if status[e] != "no"]
        gaps = sorted({b for e in partly for b in unread[e]})
        lines += [
            "",
            f"Candidate runs: {sum(len(v) for v in cand.values())} of {len(ENVS) * len(seeds)}"
            + ("" if complete else " (incomplete: not a verdict)")
            + ".",
            "",
            "Targets:",
            f"- not below `egreedy` nor `greedy` (same loss) on each env: "
            f"{sum(v == 'yes' for v in status.values())} of {len(ENVS)} envs"
            + "".join(f"; {e}: no" for e in below_envs)
            + (
                f"; not read against {', '.join(f'`{b}`' for b in gaps)} (no runs) on "
                + ("every env" if len(partly) == len(ENVS) else ", ".join(partly))
                + " (there: not below the baselines with runs)"
                if partly
                else ""
            )
            + "".join(f"; {e}: no runs" for e in ENVS if e not in status),
            f"- ahead of `egreedy` on {', '.join(AHEAD_ENVS)}: "
            f"{sum(ahead.values())} of {len(AHEAD_ENVS)}",
        ]
        if best is not None:
            lines.append(
                f"- normalised IQM at least the best other strategy's (`{best}` "
                f"{iqms[best][0]:.3f}): "
                f"{'yes' if iqms[candidate][0] >= iqms[best][0] else 'no'} "
                f"({iqms[candidate][0]:.3f})"
            )
        lines.append(
            f"- (par margin of the suite, for reference: {PAR_MARGIN:g} of each env's range)"
        )
        if candidate in iqms:
            lines += _rule_lines(iqms, candidate, par_breaks, seeds)
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"verdict_{candidate}.md").write_text(text)
    return text


#: the continual configuration's confirmation (``benchmarks/results/continual_confirm/``):
#: the candidate, its twin without iterations, the package defaults, the reward shift
CONTINUAL_ARMS = (
    "coin-greedy-td-absorbing",
    "coin-greedy-td-absorbing-never",
    "package-defaults",
    "reward-shift",
)
#: arms run on the same seeds beside the rule's, reported and not judged: the paper's
#: greedy dual-COIN at the package's defaults
CONTINUAL_BESIDE = ("package-greedy",)
CONTINUAL_SEEDS: tuple[int, ...] = (15, 16, 17, 18, 19)
CONTINUAL_OUT = _HERE / "results" / "continual_confirm"
#: the rule's (1): how far below the defaults' normalised IQM the candidate's may lie
CONTINUAL_IQM_MARGIN = 0.03
#: the rule's (2): on how many envs removing the iterations must cost AUC
CONTINUAL_ENVS_NEEDED = 2


def continual_verdict(
    out: Path = CONTINUAL_OUT,
    runs: Sequence[Mapping[str, Any]] | None = None,
    loss: str = "dqn",
) -> str:
    """The continual configuration's six-domain rule (``out/README.md``) as markdown, also
    written to ``out/verdict_continual.md``: per env the mean AUC of each arm and the 95%
    bootstrap CI of the difference without iterations minus with; the normalised IQM AUC of
    each arm (the suite's stratified bootstrap); the two conditions, judged only once every
    run has finished."""
    from coinbench.protocol import ENVS, normalise
    from coinbench.stats import stratified_iqm_ci

    cand, never, defaults = CONTINUAL_ARMS[:3]
    seeds = set(CONTINUAL_SEEDS)
    if runs is None:
        runs = _load([out])
    auc = {(e, a): _aucs(runs, e, a, loss, seeds) for e in ENVS for a in CONTINUAL_ARMS}
    lines = [
        "# The continual configuration on the six-domain suite, seeds 15-19",
        "",
        "Generated by `python benchmarks/coin_confirm.py continual` from the runs in this "
        "folder. AUC: the suite's (mean over env steps of the training return); CIs: 95% "
        "percentile bootstrap (seeds resampled within each arm), 2,000 resamples.",
        "",
        "| env | "
        + " | ".join(f"`{a}` AUC (n)" for a in CONTINUAL_ARMS)
        + f" | `{never}` minus `{cand}` [95% CI] |",
        "|---|" + "---|" * (len(CONTINUAL_ARMS) + 1),
    ]
    costs: dict[str, bool] = {}
    for env in ENVS:
        cells = [_mean_cell(auc[(env, arm)]) for arm in CONTINUAL_ARMS]
        a, b = auc[(env, never)], auc[(env, cand)]
        diff = "-"
        if a and b:
            d, lo, hi = _diff_ci(a, b)
            diff = f"{d:+.3f} [{lo:+.3f}, {hi:+.3f}]"
            costs[env] = hi < 0
        lines.append(f"| {env} | " + " | ".join(cells) + f" | {diff} |")
    beside = [
        a for a in CONTINUAL_BESIDE if any(r["strategy"] == a and r["loss"] == loss for r in runs)
    ]
    lines += _iteration_table(runs, (*CONTINUAL_ARMS[:3], *beside), loss, seeds)
    lines += ["", "| arm | normalised IQM AUC [95% CI] | runs |", "|---|---|---|"]
    iqms: dict[str, tuple[float, float, float]] = {}
    for arm in CONTINUAL_ARMS:
        scores = {e: [normalise(e, v) for v in auc[(e, arm)].values()] for e in ENVS}
        n = sum(len(v) for v in scores.values())
        if not n:
            lines.append(f"| `{arm}` | - | 0 |")
            continue
        iqms[arm] = i = stratified_iqm_ci(scores)
        lines.append(f"| `{arm}` | {i[0]:.3f} [{i[1]:.3f}, {i[2]:.3f}] | {n} |")
    expected = len(ENVS) * len(seeds)
    have = {arm: sum(len(auc[(e, arm)]) for e in ENVS) for arm in CONTINUAL_ARMS}
    complete = all(n == expected for n in have.values())
    lines += [
        "",
        "Runs: "
        + ", ".join(f"`{a}` {have[a]} of {expected}" for a in CONTINUAL_ARMS)
        + ("." if complete else " (incomplete: not a verdict)."),
    ]
    if complete:
        gap = iqms[cand][0] - iqms[defaults][0]
        ok_iqm = gap >= -CONTINUAL_IQM_MARGIN
        cost_envs = [e for e, c in costs.items() if c]
        ok_cost = len(cost_envs) >= CONTINUAL_ENVS_NEEDED
        lines += [
            "",
            "Rule (`README.md`):",
            f"1. normalised IQM not below `{defaults}`' by more than {CONTINUAL_IQM_MARGIN}: "
            f"{'yes' if ok_iqm else 'no'} ({iqms[cand][0]:.3f} against {iqms[defaults][0]:.3f}, "
            f"{gap:+.3f})",
            f"2. removing the iterations costs AUC (CI wholly below 0) on at least "
            f"{CONTINUAL_ENVS_NEEDED} envs: {'yes' if ok_cost else 'no'} ({len(cost_envs)}"
            + (f": {', '.join(cost_envs)}" if cost_envs else "")
            + ")",
            "",
            "**Adopt**: the candidate becomes the default."
            if ok_iqm and ok_cost
            else "**Not adopted**: the defaults stay.",
        ]
    for arm in beside:
        lines += _beside_table(runs, arm, defaults, loss, seeds)
    text = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / "verdict_continual.md").write_text(text)
    return text


def _beside_table(
    runs: Sequence[Mapping[str, Any]], arm: str, reference: str, loss: str, seeds
) -> list[str]:
    """Markdown lines for an arm run beside the rule's (not judged): per env its mean AUC,
    ``reference``'s, and the bootstrap CI of the difference; its normalised IQM AUC."""
    from coinbench.protocol import ENVS, normalise
    from coinbench.stats import stratified_iqm_ci

    lines = [
        "",
        f"Beside the rule (reported, not judged): `{arm}`.",
        "",
        f"| env | `{arm}` AUC (n) | `{reference}` AUC (n) | `{arm}` minus `{reference}` [95% CI] |",
        "|---|---|---|---|",
    ]
    scores: dict[str, list[float]] = {}
    for env in ENVS:
        a = _aucs(runs, env, arm, loss, seeds)
        b = _aucs(runs, env, reference, loss, seeds)
        scores[env] = [normalise(env, v) for v in a.values()]
        diff = "-"
        if a and b:
            d, lo, hi = _diff_ci(a, b)
            diff = f"{d:+.3f} [{lo:+.3f}, {hi:+.3f}]"
        lines.append(f"| {env} | {_mean_cell(a)} | {_mean_cell(b)} | {diff} |")
    n = sum(len(v) for v in scores.values())
    expected = len(ENVS) * len(seeds)
    if n:
        i = stratified_iqm_ci(scores)
        lines += [
            "",
            f"`{arm}` normalised IQM AUC: {i[0]:.3f} [{i[1]:.3f}, {i[2]:.3f}] ({n} of "
            f"{expected} runs{'' if n == expected else ', incomplete'}).",
        ]
    return lines


def _iteration_table(
    runs: Sequence[Mapping[str, Any]], arms: Sequence[str], loss: str, seeds
) -> list[str]:
    """Markdown lines: per env and arm, the COIN iterations of its runs (median, range, and
    how many runs had any), from each run file's ``coin_iterations``."""
    from coinbench.protocol import ENVS

    lines = [
        "",
        "COIN iterations per run: median (range), runs with at least one.",
        "",
        "| env | " + " | ".join(f"`{a}`" for a in arms) + " |",
        "|---|" + "---|" * len(arms),
    ]
    for env in ENVS:
        cells = []
        for arm in arms:
            counts = sorted(
                int(r.get("coin_iterations") or 0)
                for r in _cell(runs, env, arm, loss, seeds).values()
            )
            if not counts:
                cells.append("-")
                continue
            any_ = sum(c > 0 for c in counts)
            median = statistics.median(counts)
            cells.append(f"{median:g} ({counts[0]}-{counts[-1]}), {any_} of {len(counts)}")
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    return lines


def _floor_status(below: bool, missing: Sequence[str]) -> str:
    """The "not below both" cell: ``"no"`` if below a baseline that has runs, else ``"yes"``
    or, where a baseline has no runs, which ones were read and which were not.

    Examples:
        >>> _floor_status(False, []), _floor_status(True, ["greedy"])
        ('yes', 'no')
        >>> _floor_status(False, ["greedy"])
        'not below egreedy; no runs of greedy'
    """
    if below:
        return "no"
    if not missing:
        return "yes"
    present = [b for b in FLOOR_BASELINES if b not in missing]
    gap = f"no runs of {', '.join(missing)}"
    return f"not below {', '.join(present)}; {gap}" if present else gap


def _rule_lines(
    iqms: Mapping[str, Any], candidate: str, par_breaks: Mapping[str, float], seeds
) -> list[str]:
    """The adoption rule's (a) and (b) on the selection seeds; on the held-out seeds, the
    check that reverts the adoption (IQM CI upper end, par margin)."""
    _, low, high = iqms[candidate]
    breaks = "; ".join(f"{e}: {g:+.3f}" for e, g in par_breaks.items())
    missing = "" if "egreedy" in iqms else " (`egreedy` runs missing on some env)"
    par = "by more than the par margin: "
    if seeds != SELECTION_SEEDS:
        return [
            "",
            "Held-out check (`README.md`: either one reverts the adoption):",
            f"- normalised IQM CI upper end below {PREVIOUS_DEFAULT_IQM_HIGH}: "
            f"{'yes' if high < PREVIOUS_DEFAULT_IQM_HIGH else 'no'} ({high:.3f})",
            "- on some env below `egreedy`'s mean AUC "
            + par
            + ("no" if not par_breaks else f"yes; {breaks}")
            + missing,
        ]
    return [
        "",
        "Adoption rule (`README.md`; (c), the bridge, is read from the screen):",
        f"- (a) normalised IQM CI lower end above {PREVIOUS_DEFAULT_IQM_HIGH}: "
        f"{'yes' if low > PREVIOUS_DEFAULT_IQM_HIGH else 'no'} ({low:.3f})",
        "- (b) on no env below `egreedy`'s mean AUC "
        + par
        + ("yes" if not par_breaks else f"no; {breaks}")
        + missing,
    ]


def early_episodes(
    steps: Sequence[int], returns: Sequence[float], horizon: int, start: int = 0
) -> tuple[float, float, int]:
    """Mean return and mean length of the training episodes that ended after env step
    ``start`` and by env step ``horizon``.

    ``steps`` are the env steps at which the episodes ended (a run file's ``env_step``).

    Examples:
        >>> early_episodes([100, 250, 400, 900], [-10.0, -20.0, 0.0, 5.0], horizon=400)
        (-10.0, 133.33333333333334, 3)
        >>> early_episodes([100, 250, 400, 900], [-10.0, -20.0, 0.0, 5.0], 900, start=250)
        (2.5, 325.0, 2)
    """
    kept = [(s, r) for s, r in zip(steps, returns) if start < s <= horizon]
    if not kept:
        return float("nan"), float("nan"), 0
    # the first kept episode began where the last one ended by ``start`` did (or at 0);
    # the kept lengths telescope to the steps between that end and the last kept end
    begin = max((s for s in steps if s <= start), default=0)
    n = len(kept)
    return sum(r for _, r in kept) / n, (kept[-1][0] - begin) / n, n


def early(
    env: str,
    strategies: Sequence[str],
    loss: str,
    seeds: Sequence[int],
    horizon: int = 25_000,
    out: Path = DEFAULT_OUT,
    runs: Sequence[Mapping[str, Any]] | None = None,
    start: int = 0,
) -> str:
    """A Markdown table: per strategy and seed, the mean return and length of the training
    episodes finished in the first ``horizon`` env steps (the early return an AUC counts),
    or, with ``start``, of those that ended after env step ``start`` and by ``horizon``."""
    if runs is None:
        runs = _load([SUITE_RUNS, out])
    cell = {
        (r["strategy"], int(r["seed"])): r
        for r in runs
        if r["env_id"] == env and r["loss"] == loss and int(r["seed"]) in seeds
    }
    span = f"the first {horizon} env steps" if start == 0 else f"env steps {start + 1} to {horizon}"
    lines = [
        f"{env}, {loss}: training episodes finished in {span}",
        "",
        "| strategy | seed | mean return | mean length | episodes |",
        "|---|---|---|---|---|",
    ]
    for strategy in strategies:
        for seed in seeds:
            r = cell.get((strategy, seed))
            if r is None:
                lines.append(f"| `{strategy}` | {seed} | (no finished run) | | |")
                continue
            ret, length, n = early_episodes(r["steps"], r["returns"], horizon, start)
            lines.append(f"| `{strategy}` | {seed} | {ret:.1f} | {length:.0f} | {n} |")
    return "\n".join(lines)


def compare(
    a: str,
    b: str,
    loss: str,
    seeds: Sequence[int],
    out: Path = DEFAULT_OUT,
    runs: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """A Markdown table: per env, strategy ``a``'s mean AUC minus ``b``'s on ``seeds``, with
    the verdict's bootstrap CI (an env where either has no run is named, not compared)."""
    from coinbench.protocol import ENVS

    if runs is None:
        runs = _load([SUITE_RUNS, out])
    lines = [
        f"`{a}` minus `{b}` ({loss}), mean AUC, seeds {', '.join(map(str, seeds))}",
        "",
        "| env | difference [95% CI] | runs |",
        "|---|---|---|",
    ]
    for env in ENVS:
        x, y = _aucs(runs, env, a, loss, seeds), _aucs(runs, env, b, loss, seeds)
        if not x or not y:
            absent = ", ".join(name for name, got in ((a, x), (b, y)) if not got)
            lines.append(f"| {env} | no runs of {absent} | - |")
            continue
        d, lo, hi = _diff_ci(x, y)
        lines.append(f"| {env} | {d:+.3f} [{lo:+.3f}, {hi:+.3f}] | {len(x)} and {len(y)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/coin_confirm.py")
    sub = parser.add_subparsers(dest="cmd", required=True)
    v = sub.add_parser("verdict", help="tables and target verdicts from the finished runs")
    v.add_argument("--candidate", required=True, help="a strategy of coin_screen's CANDIDATES")
    v.add_argument("--loss", default="dqn", help="its loss form (default: dqn)")
    v.add_argument("--out", default=str(DEFAULT_OUT), help=f"default: {DEFAULT_OUT}")
    e = sub.add_parser("early", help="mean return and length of the early training episodes")
    e.add_argument("--env", required=True, help="an env of the suite, e.g. LunarLander-v3")
    e.add_argument("--strategies", nargs="+", required=True)
    e.add_argument("--loss", default="dqn", help="the loss form (default: dqn)")
    e.add_argument("--seeds", nargs="+", type=int, default=list(SELECTION_SEEDS))
    e.add_argument("--horizon", type=int, default=25_000, help="env steps (default: 25000)")
    e.add_argument(
        "--start", type=int, default=0, help="count episodes that end after this env step (0)"
    )
    e.add_argument("--out", default=str(DEFAULT_OUT), help=f"default: {DEFAULT_OUT}")
    c = sub.add_parser("compare", help="one strategy's mean AUC minus another's, per env")
    c.add_argument("--a", required=True, help="a strategy, e.g. coin-ending-egreedy")
    c.add_argument("--b", required=True, help="the strategy it is compared with")
    c.add_argument("--loss", default="dqn", help="the loss form of both (default: dqn)")
    c.add_argument("--seeds", nargs="+", type=int, default=list(SELECTION_SEEDS))
    c.add_argument("--out", default=str(DEFAULT_OUT), help=f"default: {DEFAULT_OUT}")
    k = sub.add_parser(
        "continual", help="the continual configuration's rule (seeds 15-19, four arms)"
    )
    k.add_argument("--out", default=str(CONTINUAL_OUT), help=f"default: {CONTINUAL_OUT}")
    args = parser.parse_args(argv)
    if args.cmd == "continual":
        print(continual_verdict(Path(args.out)))
        return 0
    if args.cmd == "compare":
        print(compare(args.a, args.b, args.loss, args.seeds, Path(args.out)))
        return 0
    if args.cmd == "early":
        if args.horizon <= 0:
            parser.error(f"--horizon must be a positive number of env steps, got {args.horizon}")
        if not 0 <= args.start < args.horizon:
            parser.error(f"--start must be in [0, --horizon), got {args.start}")
        table = early(
            args.env,
            args.strategies,
            args.loss,
            args.seeds,
            args.horizon,
            Path(args.out),
            start=args.start,
        )
        print(table)
        return 0
    print(verdict(args.candidate, args.loss, Path(args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
