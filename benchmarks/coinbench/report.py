"""The suite's Markdown report (``summary.md``) and the number formats of its tables."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from coinbench.protocol import (
    ALL_STRATEGIES,
    CLAIM_MIN_SEEDS,
    COMMON,
    ENVS,
    EVALS_PER_RUN,
    LAST_EPISODES,
    LOSSES,
    PAPER_BASELINES,
    PAR_MARGIN,
    STRATEGIES,
)

__all__ = ["SMOKE_TEST", "ci", "config_table", "digits", "fmt", "summary_markdown"]

#: what a ``--quick`` folder says instead of a verdict
SMOKE_TEST = "smoke test, not a verdict"


def fmt(x: Any, digits: int = 1) -> str:
    """A number as the tables write it (``nan``; ``never`` for an infinite step count)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "nan"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def ci(mean: Any, lo: Any, hi: Any, digits: int) -> str:
    """``mean [lo, hi]`` as the summary tables write it."""
    return f"{fmt(mean, digits)} [{fmt(lo, digits)}, {fmt(hi, digits)}]"


def digits(env_id: str) -> int:
    """Decimals of an env's returns in the tables (MiniGrid's are in [0, 1])."""
    return 3 if env_id.startswith("MiniGrid-") else 1


def config_table() -> list[str]:
    """The fixed setup as Markdown lines (quoted by summary.md)."""
    lines = [
        "| env | budget (env steps) | eval every | threshold | random-policy return |",
        "|---|---|---|---|---|",
    ]
    for env, c in ENVS.items():
        lines.append(
            f"| {env} | {c['budget']:,} | {c['budget'] // EVALS_PER_RUN:,} | {c['threshold']:g} "
            f"| {c['random']:g} |"
        )
    common = ", ".join(f"{k}={v}" for k, v in COMMON.items())
    lines += ["", f"Shared by every env and strategy: {common}."]
    strat = "; ".join(
        f"`{k}`: " + ", ".join(f"{a}={b}" for a, b in v.items()) for k, v in ALL_STRATEGIES.items()
    )
    lines += ["", f"Strategies (DQNConfig fields, all other fields default): {strat}."]
    losses = "; ".join(
        f"`{k}`: " + ", ".join(f"{a}={b}" for a, b in v.items()) for k, v in LOSSES.items()
    )
    lines += ["", f"Loss forms (each strategy runs with each): {losses}."]
    return lines


def _per_cell(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = [
        "| env | strategy | loss | seeds | budget | AUC [95% CI] | final [95% CI] | eval | steps to threshold (median, reached) | COIN iter. / offset | steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        d = digits(r["env"])
        lines.append(
            f"| {r['env']} | {r['strategy']} | {r['loss']} | {r['seeds']} | {r['budget']} "
            f"| {ci(r['auc_mean'], r['auc_lo'], r['auc_hi'], d)} "
            f"| {ci(r['final_mean'], r['final_lo'], r['final_hi'], d)} "
            f"| {fmt(r['eval_final_mean'], d)} "
            f"| {fmt(r['stt_median'], 0)} ({r['stt_reached']}/{r['seeds']}) "
            f"| {r['coin_iterations_mean']:.1f} / {r['final_offset_mean']:.3g} "
            f"| {r['steps_per_s_mean']:.0f} |"
        )
    return lines


def _aggregate(agg: Sequence[Mapping[str, Any]], envs: Mapping[str, Sequence[str]]) -> list[str]:
    lines = [
        "Per-run scores normalised as (score - random) / (threshold - random); IQM "
        "(rliable's, `scipy.stats.trim_mean(x, 0.25)`) over all runs of the envs below, 95% "
        "stratified bootstrap CI (`scipy.stats.bootstrap`), per loss form.",
        "",
    ]
    for loss, e in envs.items():
        lines.append(
            f"Envs with loss `{loss}`: {', '.join(e) if e else 'none (no env has runs of every strategy)'}."
        )
    lines += [
        "",
        "| strategy | loss | envs | runs | IQM normalised AUC [95% CI] | IQM normalised final [95% CI] |",
        "|---|---|---|---|---|---|",
    ]
    for a in agg:
        lines.append(
            f"| {a['strategy']} | {a['loss']} | {a['envs']} | {a['runs']} "
            f"| {ci(a['iqm_auc'], a['iqm_auc_lo'], a['iqm_auc_hi'], 3)} "
            f"| {ci(a['iqm_final'], a['iqm_final_lo'], a['iqm_final_hi'], 3)} |"
        )
    return lines


def _family(family: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = [
        "Difference with COIN - without (epsilon-greedy), mean over seeds [95% bootstrap "
        "CI]; effect from the AUC difference's CI (excludes 0 or not; fewer than "
        f"{CLAIM_MIN_SEEDS} seeds a side: not enough runs). Losses: without / with.",
        "",
        "| env | variant | losses | seeds (without / with) | AUC without / with | AUC difference [95% CI] | final without / with | final difference [95% CI] | effect |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in family:
        d = digits(f["env"])
        lines.append(
            f"| {f['env']} | {f['variant']} (`{f['without_coin']}` / `{f['with_coin']}`) "
            f"| {f['loss_without']} / {f['loss_with']} "
            f"| {f['seeds_without']} / {f['seeds_with']} "
            f"| {fmt(f['auc_without'], d)} / {fmt(f['auc_with'], d)} "
            f"| {ci(f['auc_diff'], f['auc_diff_lo'], f['auc_diff_hi'], d)} "
            f"| {fmt(f['final_without'], d)} / {fmt(f['final_with'], d)} "
            f"| {ci(f['final_diff'], f['final_diff_lo'], f['final_diff_hi'], d)} "
            f"| **{f['effect']}** |"
        )
    return lines


def _claims(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    lines = [
        "more sample-efficient: the 95% CI of mean AUC(COIN) - mean AUC(b) above 0 for every "
        f"paper baseline b ({', '.join(PAPER_BASELINES)}); on par: that CI vs the best "
        f"paper baseline inside +-{PAR_MARGIN:g} x (threshold - random); not enough runs: "
        f"fewer than {CLAIM_MIN_SEEDS} seeds in a cell. COIN and the baselines with the same "
        "loss form; a row marked *mixed losses* compares across loss forms (runs from before "
        "the loss axis) and so mixes the offset with the loss.",
        "",
        "| env | claim | COIN variant | loss (COIN / baselines) | verdict | COIN AUC [95% CI] (n) | AUC difference vs baselines [95% CI] | vs reward-shift | vs greedy | detail |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in claims:
        d = digits(c["env"])
        losses = f"{c['loss']} / {c['baseline_loss']}"
        if c["loss"] != c["baseline_loss"]:
            losses += " (*mixed losses*)"
        lines.append(
            f"| {c['env']} | {c['claim']} | {c['coin_variant']} | {losses} | **{c['verdict']}** "
            f"| {ci(c['coin_auc'], c['coin_auc_lo'], c['coin_auc_hi'], d)} ({c['coin_seeds']}) "
            f"| {c['auc_difference_vs_baselines']} | {c['vs_reward_shift']} | {c['vs_greedy']} "
            f"| {c['detail']} |"
        )
    return lines


def summary_markdown(
    runs: Sequence[Mapping[str, Any]],
    cells: Mapping[tuple[str, str, str], Sequence[Any]],
    *,
    summary: Sequence[Mapping[str, Any]],
    aggregated: tuple[Sequence[Mapping[str, Any]], Mapping[str, Sequence[str]]],
    claims: Sequence[Mapping[str, Any]],
    family: Sequence[Mapping[str, Any]],
    quick: bool,
    has_baselines: bool,
    pngs: Sequence[str] = (),
    plot_error: str | None = None,
) -> str:
    """``summary.md`` from the tables of :func:`coinbench.summary.write_summary`."""
    title = (
        "# DQN suite: dual-COIN and baselines on six domains (paper Section 5.2)"
        if has_baselines or not family
        else "# DQN suite: COIN across the value-based family (Double DQN, n-step, PER)"
    )
    lines = [title, ""]
    if quick:
        lines += [f"**Quick mode: {SMOKE_TEST}** (tiny budgets; claims are not judged).", ""]
    lines += [
        f"{len(runs)} finished runs. Definitions and the claim criterion (fixed before any "
        "result): `benchmarks/coinbench/protocol.py` docstring.",
        "",
        "## Setup",
        "",
        *config_table(),
        "",
    ]
    hours = sum(r.get("total_wall_s", r["wall_time_s"]) for r in runs) / 3600
    lines += [
        f"Run time: {hours:.2f} CPU-hours in all (sum of the runs' wall times, one core and "
        f"one torch thread each, {len(runs)} runs).",
        "",
    ]
    scales = sorted({r.get("suite", {}).get("budget_scale", 1.0) for r in runs})
    if scales != [1.0] or any(r.get("suite", {}).get("budget_override") for r in runs):
        lines += [
            f"Budgets used differ from the table (scale {scales}); see the budget column.",
            "",
        ]
    lines += [
        "## Per env, strategy and loss form",
        "",
        "AUC: average over env steps of the training episode return; final: mean of the last "
        f"{LAST_EPISODES} training episodes; both mean [95% bootstrap CI] over seeds. Steps to "
        f"threshold: first step at which the last-{LAST_EPISODES} mean reaches the threshold "
        "(median over seeds; reached/seeds). Eval: last greedy evaluation (mean over seeds).",
        "",
        *_per_cell(summary),
    ]
    strategies_run = {r["strategy"] for r in runs}
    losses_run = [x for x in LOSSES if any(k[2] == x for k in cells)]
    if family and not has_baselines:  # a value-family folder: its own envs and strategies
        envs_run = {r["env_id"] for r in runs}
        wanted = [
            (e, s) for e in ENVS if e in envs_run for s in ALL_STRATEGIES if s in strategies_run
        ]
    else:
        wanted = [(e, s) for e in ENVS for s in STRATEGIES]
    missing = [f"{e} x {s} x {x}" for e, s in wanted for x in LOSSES if (e, s, x) not in cells]
    if missing:
        lines += ["", f"No finished run yet ({len(missing)} cells): {', '.join(missing)}."]
    if len(losses_run) < len(LOSSES):
        lines += ["", f"Loss forms with runs: {', '.join(losses_run)}."]
    lines += ["", "## Aggregate over envs", "", *_aggregate(*aggregated)]
    if family:
        lines += ["", "## COIN within each value-based variant", "", *_family(family)]
    lines += ["", "## Paper claims", ""]
    if quick:
        lines += [f"Not judged: {SMOKE_TEST}."]
    elif not has_baselines:
        lines += [
            "Not judged here (no runs of the paper's baselines "
            f"{', '.join(b for b in PAPER_BASELINES if b != 'egreedy')})."
        ]
    else:
        lines += _claims(claims)
    if plot_error:
        lines += ["", f"Plots skipped: {plot_error}."]
    if pngs:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in pngs]
    return "\n".join(lines) + "\n"
