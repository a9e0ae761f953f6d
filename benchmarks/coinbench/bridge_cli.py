"""The bridge benchmark's command line: ``python benchmarks/bridge.py [--quick] [--out DIR]
[--workers N] [--panels a,b]`` (Figure 2 of the COIN paper; setup and criteria in
:mod:`coinbench.bridge`)."""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict

import torch

from coinbench.bridge import PANELS, Config, Panel, _worker, make_groups
from coinbench.bridge_report import _write_panel, evaluate_claims, panel_summary, summary_markdown
from coinbench.paths import fresh_out, prepare_out
from coinbench.report import SMOKE_TEST

__all__ = ["build_parser", "main", "run"]

EXIT_OK, EXIT_USAGE = 0, 2


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The benchmark's argument parser; ``prog`` names the command in ``--help``."""
    names = ",".join(p.name for p in PANELS)
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Figure 2 of the COIN paper: six tabular exploration strategies on the "
        "bridge problem, six panels, 10,000 episodes, 5 seeds.",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{SMOKE_TEST}: 1,000 episodes, 2 seeds; claims are not judged",
    )
    parser.add_argument(
        "--out",
        default=None,
        help="output folder (default: a fresh runs/bench/bridge-<timestamp>; the committed "
        "results: --out benchmarks/results/bridge)",
    )
    parser.add_argument(
        "--workers", type=int, default=2, help="processes running jobs in parallel (default: 2)"
    )
    parser.add_argument(
        "--panels",
        default=names,
        help=f"comma-separated panels to run (default: all of {names})",
    )
    return parser


def main(argv: Sequence[str] | None = None, *, prog: str | None = None) -> int:
    """Command line; returns 0 (done) or 2 (bad usage: nothing was run or written)."""
    parser = build_parser(prog)
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as stop:  # --help: 0; bad usage: 2 (argparse printed why)
        return int(stop.code or 0)
    names = [n for n in args.panels.split(",") if n]
    valid = [p.name for p in PANELS]
    bad = [n for n in names if n not in valid]
    error = None
    if bad or not names:
        error = f"unknown panel(s) {bad or names!r} in --panels; choose from {','.join(valid)}"
    elif args.workers < 1:
        error = f"--workers must be >= 1, got {args.workers}"
    if error is None:
        try:
            out = prepare_out(args.out) if args.out else fresh_out("bridge")
        except OSError as err:
            error = str(err)
    if error is not None:
        print(f"{parser.prog}: {error}", file=sys.stderr)
        return EXIT_USAGE
    args.out = str(out)
    run(args, argv)
    return EXIT_OK


def run(args: argparse.Namespace, argv: Sequence[str] | None = None) -> dict:
    """Runs the panels of ``args`` (parsed by :func:`build_parser`, checked) and writes the
    results into ``args.out``; returns the per-panel summaries, the claims and run info."""
    cfg = Config()
    if args.quick:
        cfg = Config(episodes=1000, seeds=2, switch_at_episode=500)
    panels = [p for p in PANELS if p.name in args.panels.split(",")]
    if args.quick:
        panels = [Panel(p.name, p.H, p.slip_prob, p.nonstationary, 200, p.claim) for p in panels]
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    jobs = [(g, cfg, s) for g, s in make_groups(panels, tuple(cfg.strategies))]
    pool = None
    if args.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(min(args.workers, len(jobs)))
    try:
        return _run_and_write(args, argv, cfg, panels, jobs, pool, t0, cpu0)
    finally:
        if pool is not None:
            pool.close()
            pool.join()


def _run_and_write(args, argv, cfg, panels, jobs, pool, t0, cpu0) -> dict:
    if pool is not None:
        group_results = pool.map(_worker, jobs, chunksize=1)
    else:
        torch.set_num_threads(1)
        group_results = [_worker(j) for j in jobs]
    run_seconds = time.perf_counter() - t0
    groups_info = []
    for res in group_results:
        groups_info.append(
            {
                k: res[k]
                for k in (
                    "panels",
                    "strategies",
                    "copies",
                    "steps",
                    "batched_steps",
                    "seconds",
                    "cpu_seconds",
                    "copy_steps",
                )
            }
        )
        print(
            f"{'+'.join(res['panels'])} [{', '.join(res['strategies'])}]: {res['steps']:,} env "
            f"steps ({res['batched_steps']:,} batched steps x {res['copies']} copies) in "
            f"{res['seconds']:.1f} s wall, {res['cpu_seconds']:.1f} s CPU",
            flush=True,
        )
    # each panel's [K, S, E] returns, strategies in cfg order, gathered from its jobs
    per = {p.name: {} for p in panels}
    coin_its = {p.name: None for p in panels}
    copy_steps = {p.name: {} for p in panels}
    for res in group_results:
        for name, ret in res["returns"].items():
            for k, s in enumerate(res["strategies"]):
                per[name][s] = ret[k]
            copy_steps[name].update(res["copy_steps"][name])
            if "coin" in res["strategies"]:
                coin_its[name] = res["coin_iterations"][name]
    by_panel = {}
    all_rows = []
    writes = []
    for p in panels:
        ret = torch.stack([per[p.name][s] for s in cfg.strategies])
        rows = panel_summary(p, cfg, ret)
        by_panel[p.name] = {"summary": rows, "coin_iterations": coin_its[p.name]}
        all_rows += rows
        writes.append((args.out, p, cfg, ret))
    if pool is not None:  # the CSVs and PNGs of the panels, in parallel
        pool.map(_write_panel, writes, chunksize=1)
    else:
        for w in writes:
            _write_panel(w)
    claims = [] if args.quick else evaluate_claims(by_panel, cfg)
    total_steps = sum(g["steps"] for g in groups_info)
    result_steps = sum(sum(v) for d in copy_steps.values() for v in d.values())
    total_seconds = time.perf_counter() - t0
    info = {
        "command": "python benchmarks/bridge.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "config": {**asdict(cfg), "strategies": list(cfg.strategies)},
        "panels": [asdict(p) for p in panels],
        "time_limit_steps": {p.name: cfg.steps_per_H * p.H for p in panels},
        "total_env_steps": total_steps,
        "result_env_steps": result_steps,
        "run_seconds": run_seconds,
        "total_seconds_with_outputs": total_seconds,
        "env_steps_per_second": total_steps / run_seconds,
        "result_env_steps_per_second": result_steps / run_seconds,
        "cpu_seconds_of_runs": sum(g["cpu_seconds"] for g in groups_info),
        "main_process_cpu_seconds": time.process_time() - cpu0,
        "groups": groups_info,
        "copy_steps": copy_steps,
        "coin_iterations": {k: v["coin_iterations"] for k, v in by_panel.items()},
        "workers": args.workers,
        "machine": f"{platform.platform()}, {os.cpu_count()} CPU cores, no GPU, torch {torch.__version__}",
    }
    with open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        keys = list(dict.fromkeys(k for r in all_rows for k in r))  # first-seen order
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(all_rows)
    if claims:
        with open(os.path.join(args.out, "claims.csv"), "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(claims[0]))
            w.writeheader()
            w.writerows(claims)
    with open(os.path.join(args.out, "run_info.json"), "w") as f:
        json.dump(info, f, indent=2)
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(summary_markdown(by_panel, claims, info))
    print(
        f"total: {result_steps:,} env steps up to each copy's last episode "
        f"({total_steps:,} computed), {run_seconds:.1f} s of runs "
        f"({result_steps / run_seconds:,.0f} env steps/s; {total_steps / run_seconds:,.0f} "
        f"computed), {info['cpu_seconds_of_runs']:.1f} s CPU in the runs, "
        f"{total_seconds:.1f} s with outputs"
    )
    if args.quick:
        print(f"claims: not judged ({SMOKE_TEST}) -> {args.out}")
    for c in claims:
        print(
            f"claim ({c['claim']}): {'reproduced' if c['reproduced'] else 'NOT reproduced'} -- {c['measured']}"
        )
    return {"panels": by_panel, "claims": claims, "info": info}
