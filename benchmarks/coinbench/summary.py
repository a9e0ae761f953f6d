"""The suite's tables from its finished runs: per env, strategy and loss form; the normalised
aggregate per loss form; and :func:`write_summary`, which writes them with the claims, the
Markdown report and the plots."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from coinbench.protocol import (
    ALL_STRATEGIES,
    ENVS,
    LAST_EPISODES,
    LOSSES,
    PAPER_BASELINES,
    VALUE_FAMILY,
    SuiteError,
    normalise,
    recorded_loss,
)
from coinbench.report import digits as _digits
from coinbench.report import fmt as _fmt
from coinbench.stats import (
    CONFIDENCE,
    RESAMPLES,
    area_under_curve,
    bootstrap_ci,
    final_return,
    steps_to_threshold,
    stratified_iqm_ci,
)

__all__ = ["aggregate", "cells_of", "load_runs", "run_scores", "summarise", "write_summary"]

Cell = tuple[str, str, str]  # (env, strategy, loss form)


def load_runs(out: str | os.PathLike) -> list[dict[str, Any]]:
    """Every finished run (JSON present) under ``out/runs`` with its curves.

    Adds ``loss`` (the loss form its settings record), ``steps``/``returns`` (training
    episodes) and ``eval_steps``/``eval_returns``.
    """
    from coinbench.runner import read_eval_csv
    from torchrl_coin.results import read_episode_csv

    runs = []
    for meta_path in sorted((Path(out) / "runs").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        meta["loss"] = recorded_loss(meta["settings"])
        stem = meta_path.with_suffix("")
        meta["steps"], meta["returns"] = read_episode_csv(f"{stem}.csv")
        eval_path = Path(f"{stem}_eval.csv")
        meta["eval_steps"], meta["eval_returns"] = (
            read_eval_csv(eval_path) if eval_path.exists() else ([], [])
        )
        runs.append(meta)
    return runs


def cells_of(runs: Sequence[Mapping[str, Any]]) -> dict[Cell, list[Mapping[str, Any]]]:
    """Runs grouped by ``(env, strategy, loss form)``, each group in seed order."""
    cells: dict[Cell, list[Mapping[str, Any]]] = {}
    for r in sorted(runs, key=lambda r: r["seed"]):
        cells.setdefault((r["env_id"], r["strategy"], r["loss"]), []).append(r)
    return cells


def run_scores(r: Mapping[str, Any]) -> dict[str, float]:
    """One run's AUC, final return, steps to threshold and last greedy evaluation."""
    budget = int(r["settings"]["total_steps"])
    return {
        "auc": area_under_curve(r["steps"], r["returns"], budget),
        "final": final_return(r["returns"], LAST_EPISODES),
        "stt": steps_to_threshold(
            r["steps"], r["returns"], ENVS[r["env_id"]]["threshold"], LAST_EPISODES
        ),
        "eval_final": r["eval_returns"][-1] if r["eval_returns"] else math.nan,
    }


def _ordered(cells: Mapping[Cell, Any]) -> list[Cell]:
    return [(e, s, x) for e in ENVS for s in ALL_STRATEGIES for x in LOSSES if (e, s, x) in cells]


def summarise(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (env, strategy, loss form) with runs: the per-env statistics."""
    rows = []
    cells = cells_of(runs)
    for env, strategy, loss in _ordered(cells):
        group = cells[(env, strategy, loss)]
        sc = [run_scores(r) for r in group]
        auc = bootstrap_ci([s["auc"] for s in sc], confidence=CONFIDENCE, resamples=RESAMPLES)
        fin = bootstrap_ci([s["final"] for s in sc], confidence=CONFIDENCE, resamples=RESAMPLES)
        stt = [s["stt"] for s in sc]
        srt = sorted(stt)
        n = len(srt)
        median = srt[n // 2] if n % 2 else (srt[n // 2 - 1] + srt[n // 2]) / 2
        evals = [s["eval_final"] for s in sc if not math.isnan(s["eval_final"])]
        rows.append(
            {
                "env": env,
                "strategy": strategy,
                "loss": loss,
                "seeds": n,
                "seed_list": " ".join(str(r["seed"]) for r in group),
                "budget": " ".join(
                    str(b) for b in sorted({int(r["settings"]["total_steps"]) for r in group})
                ),
                "auc_mean": auc[0],
                "auc_lo": auc[1],
                "auc_hi": auc[2],
                "final_mean": fin[0],
                "final_lo": fin[1],
                "final_hi": fin[2],
                "eval_final_mean": sum(evals) / len(evals) if evals else math.nan,
                "threshold": ENVS[env]["threshold"],
                "stt_median": median,
                "stt_reached": sum(math.isfinite(x) for x in stt),
                "stt_per_seed": " ".join(_fmt(x, 0) for x in stt),
                "coin_iterations_mean": sum(r["coin_iterations"] for r in group) / n,
                "final_offset_mean": sum(r["final_offset"] for r in group) / n,
                "steps_per_s_mean": sum(r["steps_per_s"] for r in group) / n,
                "auc_per_seed": " ".join(_fmt(s["auc"], _digits(env)) for s in sc),
                "final_per_seed": " ".join(_fmt(s["final"], _digits(env)) for s in sc),
            }
        )
    return rows


def aggregate(
    runs: Sequence[Mapping[str, Any]],
) -> tuple[list[dict[str, Any]], dict[str, list[str]]]:
    """Normalised IQM (stratified bootstrap CI) of AUC and final return per strategy and
    loss form.

    Within each loss form, uses the envs in which every strategy of that form has at
    least one run; returns the rows and, per loss form, those envs.
    """
    cells = cells_of(runs)
    rows, envs_by_loss = [], {}
    for loss in LOSSES:
        strategies = [s for s in ALL_STRATEGIES if any(k[1:] == (s, loss) for k in cells)]
        if not strategies:
            continue
        envs = [e for e in ENVS if all((e, s, loss) in cells for s in strategies)]
        envs_by_loss[loss] = envs
        for s in strategies:
            by_env_auc, by_env_final = {}, {}
            for e in envs:
                sc = [run_scores(r) for r in cells[(e, s, loss)]]
                by_env_auc[e] = [normalise(e, x["auc"]) for x in sc]
                by_env_final[e] = [normalise(e, x["final"]) for x in sc]
            a = stratified_iqm_ci(by_env_auc)
            f = stratified_iqm_ci(by_env_final)
            rows.append(
                {
                    "strategy": s,
                    "loss": loss,
                    "envs": len(envs),
                    "runs": sum(len(v) for v in by_env_auc.values()),
                    "iqm_auc": a[0],
                    "iqm_auc_lo": a[1],
                    "iqm_auc_hi": a[2],
                    "iqm_final": f[0],
                    "iqm_final_lo": f[1],
                    "iqm_final_hi": f[2],
                }
            )
    return rows, envs_by_loss


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    from torchrl_coin.results import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow(dict(r))
    return atomic_write_text(path, buf.getvalue())


def write_summary(out: str | os.PathLike, *, plots: bool = True) -> dict[str, Path]:
    """Writes summary.md, summary.csv, aggregate.csv, claims.csv / value_family.csv and the
    PNGs from the finished runs; returns the paths written.

    A folder of ``--quick`` runs is a smoke test: its claims are not judged (no claims.csv;
    summary.md says so). Raises :class:`~coinbench.protocol.SuiteError` when there is no
    finished run.
    """
    from coinbench.claims import compare_value_family, judge_claims
    from coinbench.report import summary_markdown
    from torchrl_coin.results import atomic_write_text

    out = Path(out)
    runs = load_runs(out)
    if not runs:
        raise SuiteError(f"no finished runs under {out / 'runs'}; run the sweep first")
    quick = any(r.get("suite", {}).get("quick") for r in runs)
    strategies_run = {r["strategy"] for r in runs}
    # the paper's claims need its baselines; a value-family folder has only epsilon-greedy
    has_baselines = any(b in strategies_run for b in PAPER_BASELINES if b != "egreedy")
    aggregated = aggregate(runs)
    tables = {
        "summary.csv": summarise(runs),
        "aggregate.csv": aggregated[0],
        "claims.csv": judge_claims(runs) if has_baselines and not quick else [],
        "value_family.csv": compare_value_family(runs)
        if strategies_run & set(VALUE_FAMILY)
        else [],
    }
    written = {}
    for name, rows in tables.items():
        if rows:
            written[name] = _write_csv(out / name, rows)
    cells = cells_of(runs)
    pngs: dict[str, Path] = {}
    plot_error = None
    if plots:
        from coinbench import plots as plotting

        try:
            pngs = plotting.plot_all(out, cells, tables["value_family.csv"], aggregated)
        except ImportError as err:  # pragma: no cover - depends on the install
            plot_error = str(err)
    written.update(pngs)
    text = summary_markdown(
        runs,
        cells,
        summary=tables["summary.csv"],
        aggregated=aggregated,
        claims=tables["claims.csv"],
        family=tables["value_family.csv"],
        quick=quick,
        has_baselines=has_baselines,
        pngs=list(pngs),
        plot_error=plot_error,
    )
    written["summary.md"] = atomic_write_text(out / "summary.md", text)
    return written
