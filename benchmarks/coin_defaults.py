"""The coin_defaults experiment: which trigger and which offset should DualCOIN use by default?

Runs DQN + dual-COIN on CartPole-v1 (50k steps) and MountainCar-v0 (120k steps),
5 seeds each, for every trigger (one-shot as the reference code behaves,
continual dispersion, TD-error convergence, fixed schedule) with the plain and
the terminal-consistent offset, plus annealed epsilon-greedy for context.

Resumable: each finished run writes ``runs/<env>__<config>__<seed>.json`` (after
its CSV); a run whose JSON exists is never redone. Two runs at a time on 2 cores.

    python benchmarks/coin_defaults.py run [--envs ...] [--configs ...] [--seeds 0 1 2 3 4]
    python benchmarks/coin_defaults.py summary

The summary writes ``summary.md``/``summary.csv`` (final return = mean of the last
10 training episodes, mean and 95% bootstrap CI over seeds; area under the return
curve; COIN iterations and offset at the end) and one PNG per env, from seeds 0-4,
the seeds the defaults were chosen on. Runs of seeds from 5 on (held out: run after
the choice) get their own table in ``summary.md`` and ``summary_heldout.csv``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

OUT = Path(__file__).resolve().parent / "results" / "coin_defaults"
BUDGETS = {"CartPole-v1": 50_000, "MountainCar-v0": 120_000}
THRESHOLDS = {"CartPole-v1": 475.0, "MountainCar-v0": -110.0}
# The defaults were chosen on seeds 0-4 (the rule in results/coin_defaults/README.md).
# Seeds from 5 on were run after the choice, to see how it carries to seeds it was not
# chosen on; the summary keeps them in their own table and never pools the two.
SELECTION_SEEDS = frozenset(range(5))

# name -> DQNConfig fields; triggers are described as data and built in the worker.
# Every entry names its loss, trigger, bonus rule and offset form, so that a change of
# the package's defaults never changes what a config (and its committed runs) means.
CONFIGS: dict[str, dict[str, Any]] = {
    "one-shot/plain": dict(
        trigger=("one-shot",), bonus_rule="reference", terminal="plain", loss="dqn"
    ),
    "one-shot/terminal": dict(
        trigger=("one-shot",), bonus_rule="reference", terminal="closed-form", loss="dqn"
    ),
    "dispersion/plain": dict(
        trigger=("dispersion",), bonus_rule="paper", terminal="plain", loss="dqn"
    ),
    "dispersion/terminal": dict(
        trigger=("dispersion",), bonus_rule="paper", terminal="closed-form", loss="dqn"
    ),
    "td-error/plain": dict(trigger=("td-error",), bonus_rule="paper", terminal="plain", loss="dqn"),
    "td-error/terminal": dict(
        trigger=("td-error",), bonus_rule="paper", terminal="closed-form", loss="dqn"
    ),
    "schedule/plain": dict(trigger=("schedule",), bonus_rule="paper", terminal="plain", loss="dqn"),
    "schedule/terminal": dict(
        trigger=("schedule",), bonus_rule="paper", terminal="closed-form", loss="dqn"
    ),
    "egreedy": dict(strategy="egreedy", loss="dqn"),
    # the reward-scale guard (offset <= 1 x max |r|), added for the runaway seen with
    # continual dispersion on a stuck agent (DESIGN.md); same triggers otherwise
    "dispersion-capped/plain": dict(
        trigger=("dispersion",),
        bonus_rule="paper",
        terminal="plain",
        max_offset_ratio=1.0,
        loss="dqn",
    ),
    "dispersion-capped/terminal": dict(
        trigger=("dispersion",),
        bonus_rule="paper",
        terminal="closed-form",
        max_offset_ratio=1.0,
        loss="dqn",
    ),
    # the authors' loss form (untaken actions regressed to the target network,
    # torchrl_coin.objectives.AllActionDQNLoss), added after every taken-action config
    # failed MountainCar seed 0 (-200), the reference-equivalent one-shot/plain included
    # (other_actions_weight=1.0: these ran before the weight was a setting, with the
    # authors' loss; pinned so that the names keep their meaning as the default moves)
    "one-shot/plain/all-action": dict(
        trigger=("one-shot",),
        bonus_rule="reference",
        terminal="plain",
        loss="all-action",
        other_actions_weight=1.0,
    ),
    "one-shot/terminal/all-action": dict(
        trigger=("one-shot",),
        bonus_rule="reference",
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=1.0,
    ),
    "dispersion-capped/plain/all-action": dict(
        trigger=("dispersion",),
        bonus_rule="paper",
        terminal="plain",
        max_offset_ratio=1.0,
        loss="all-action",
        other_actions_weight=1.0,
    ),
    "dispersion-capped/terminal/all-action": dict(
        trigger=("dispersion",),
        bonus_rule="paper",
        terminal="closed-form",
        max_offset_ratio=1.0,
        loss="all-action",
        other_actions_weight=1.0,
    ),
    # added 2026-12-14, before any of their results: the chosen default's loss with
    # a smaller weight on the untaken actions' term ("other_actions_weight < 1", listed as
    # not run in the README's first write-up).
    # The all-action loss is what makes MountainCar work (taken-action DQNLoss: -200 with
    # every trigger) and what seems to hurt CartPole (DQNLoss one-shot/terminal seed 0:
    # 500; all-action: 304.1 mean over 5 seeds). Screen both weights on CartPole (5
    # seeds), then run MountainCar (5 seeds) for the one with the higher CartPole mean
    # final return if that beats the default's 304.1; the rule for the default (README)
    # is unchanged.
    "one-shot/terminal/all-action-w0.1": dict(
        trigger=("one-shot",),
        bonus_rule="reference",
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=0.1,
    ),
    "one-shot/terminal/all-action-w0.3": dict(
        trigger=("one-shot",),
        bonus_rule="reference",
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    # added 2026-12-15 (01:46 UTC, commit b61df94), before any of their results: what the
    # 2026-12-14 write-up listed as not measured at the new default weight. The no-offset ablation at w = 0.3 (what the
    # offset adds to greedy acting + the w = 0.3 loss) and the TD-error and schedule
    # triggers with the default's loss and offset form (the triggers as above). They do
    # not change the rule for the default (README); a config that beats the default by
    # that rule on 5 seeds of both envs would become the default.
    "greedy-no-offset/all-action-w0.3": dict(
        trigger=("one-shot",),
        bonus_rule=0.0,
        eps_b=0.0,
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    "td-error/terminal/all-action-w0.3": dict(
        trigger=("td-error",),
        bonus_rule="paper",
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    "schedule/terminal/all-action-w0.3": dict(
        trigger=("schedule",),
        bonus_rule="paper",
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    # added 2026-12-15 (08:10 UTC), before any of their results: the default's loss (w = 0.3)
    # with the guarded continual dispersion trigger, and with the plain offset (the two
    # cells of the grid listed as not run at the default weight). The rule for
    # the default is unchanged.
    "dispersion-capped/terminal/all-action-w0.3": dict(
        trigger=("dispersion",),
        bonus_rule="paper",
        terminal="closed-form",
        max_offset_ratio=1.0,
        loss="all-action",
        other_actions_weight=0.3,
    ),
    "one-shot/plain/all-action-w0.3": dict(
        trigger=("one-shot",),
        bonus_rule="reference",
        terminal="plain",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    # added 2026-12-15 (11:19 UTC, commit 72e70cb), before any of their results: the plain offset with the
    # default's loss (w = 0.3) for the three other triggers, so that the all-action
    # option has every trigger x offset cell of the grid (dispersion with the
    # guard only: unguarded it runs away, above). The rule for the default is unchanged.
    "dispersion-capped/plain/all-action-w0.3": dict(
        trigger=("dispersion",),
        bonus_rule="paper",
        terminal="plain",
        max_offset_ratio=1.0,
        loss="all-action",
        other_actions_weight=0.3,
    ),
    "td-error/plain/all-action-w0.3": dict(
        trigger=("td-error",),
        bonus_rule="paper",
        terminal="plain",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    "schedule/plain/all-action-w0.3": dict(
        trigger=("schedule",),
        bonus_rule="paper",
        terminal="plain",
        loss="all-action",
        other_actions_weight=0.3,
    ),
    "egreedy/all-action": dict(strategy="egreedy", loss="all-action", other_actions_weight=1.0),
    # the ablation of the all-action results: greedy acting and the all-action loss
    # with no offset at all (B = 0 throughout: eps_b = 0, a zero constant bonus)
    "greedy-no-offset/all-action": dict(
        trigger=("one-shot",),
        bonus_rule=0.0,
        eps_b=0.0,
        terminal="closed-form",
        loss="all-action",
        other_actions_weight=1.0,
    ),
}


def build_trigger(spec: tuple[str, ...]):
    """Trigger objects of the sweep, fixed before any result was seen."""
    from torchrl_coin.coin import ScheduleTrigger, TDErrorTrigger

    kind = spec[0]
    if kind in ("one-shot", "dispersion"):
        return kind
    if kind == "td-error":
        # mean |TD error| of the last 1,000 minibatches under 1% of the value scale
        # (mean |max_a Q| over 1,024 stored states), at least 5,000 updates apart
        return TDErrorTrigger(
            0.01, window=1000, reduction="mean", relative=True, min_updates_between=5000
        )
    if kind == "schedule":
        return ScheduleTrigger(10_000, unit="steps")
    raise ValueError(kind)


def run_name(env_id: str, config: str, seed: int) -> str:
    return f"{env_id}__{config.replace('/', '-')}__{seed}"


def run_one(env_id: str, config: str, seed: int, out: str) -> str:
    """Trains one run and writes its CSV and JSON (the JSON marks the run finished)."""
    from torchrl_coin.results import write_episode_csv, write_json
    from torchrl_coin.training import DQNConfig, config_dict, train_dqn

    # the grid ran before the scaled start existed: every config starts at eps_b; every
    # COIN config acts greedily (strategy "dual-coin")
    fields = {"strategy": "dual-coin", "initial_fraction": None, **CONFIGS[config]}
    if "trigger" in fields:
        fields["trigger"] = build_trigger(fields["trigger"])
    cfg = DQNConfig(env_id=env_id, total_steps=BUDGETS[env_id], seed=seed, **fields)
    runs = Path(out) / "runs"
    name = run_name(env_id, config, seed)
    # a killed sweep resumes this run from its last checkpoint (the same result as an
    # uninterrupted run, see tests/test_resume.py)
    ckpt = runs / f"{name}.ckpt"
    result = train_dqn(cfg, checkpoint_path=ckpt, checkpoint_every=10_000, resume=ckpt.is_file())
    write_episode_csv(runs / f"{name}.csv", result.episode_steps, result.episode_returns)
    write_json(
        runs / f"{name}.json",
        {
            "env_id": env_id,
            "config": config,
            "seed": seed,
            "settings": config_dict(cfg),
            "episodes": len(result.episode_returns),
            "coin_iterations": result.iterations,
            "final_offset": result.final_offset,
            "coin_history": [list(h) for h in result.coin_history],
            "wall_time_s": result.wall_time,
            "steps_per_s": result.steps_per_second,
            "resumed_at": result.resumed_at,
            "resumed_exact": result.resumed_exact,
        },
    )
    ckpt.unlink(missing_ok=True)  # the JSON marks the run finished
    return name


def cmd_run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    todo = [
        (env, cfg, seed)
        for seed in args.seeds
        for env in args.envs
        for cfg in args.configs
        if not (out / "runs" / f"{run_name(env, cfg, seed)}.json").exists()
    ]
    print(f"{len(todo)} runs to do ({args.workers} at a time)", flush=True)
    ctx = mp.get_context("spawn")
    start = time.time()
    with cf.ProcessPoolExecutor(
        max_workers=args.workers, mp_context=ctx, max_tasks_per_child=1
    ) as pool:
        futures = {pool.submit(run_one, *job, str(out)): job for job in todo}
        for i, fut in enumerate(cf.as_completed(futures), 1):
            job = futures[fut]
            try:
                name = fut.result()
                print(f"[{i}/{len(todo)}] {name} done ({time.time() - start:.0f}s)", flush=True)
            except Exception as err:  # a failed run is reported, the sweep goes on
                print(f"[{i}/{len(todo)}] {job} FAILED: {err!r}", flush=True)
    return 0


def load_runs(out: Path) -> list[dict[str, Any]]:
    from torchrl_coin.results import read_episode_csv

    runs = []
    for meta_path in sorted((out / "runs").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        meta["steps"], meta["returns"] = read_episode_csv(meta_path.with_suffix(".csv"))
        runs.append(meta)
    return runs


def summary_rows(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (env, config) over the given runs: final return, AUC, targets met."""
    from coinbench.stats import (
        area_under_curve,
        bootstrap_ci,
        final_return,
        steps_to_threshold,
    )

    rows = []
    for env in BUDGETS:
        for cfg in CONFIGS:
            group = [r for r in runs if r["env_id"] == env and r["config"] == cfg]
            if not group:
                continue
            group.sort(key=lambda r: r["seed"])
            finals = [final_return(r["returns"], 10) for r in group]
            aucs = [area_under_curve(r["steps"], r["returns"], BUDGETS[env]) for r in group]
            f, flo, fhi = bootstrap_ci(finals)
            a, alo, ahi = bootstrap_ci(aucs)
            reached = [
                steps_to_threshold(r["steps"], r["returns"], THRESHOLDS[env], 10) for r in group
            ]
            rows.append(
                {
                    "env": env,
                    "config": cfg,
                    "seeds": len(group),
                    "final_mean": f,
                    "final_lo": flo,
                    "final_hi": fhi,
                    "auc_mean": a,
                    "auc_lo": alo,
                    "auc_hi": ahi,
                    "solved": sum(x >= THRESHOLDS[env] for x in finals),
                    # seeds whose last-10 mean reached the target at some point in the budget
                    "reached": sum(s <= BUDGETS[env] for s in reached),
                    "iterations_mean": sum(r["coin_iterations"] for r in group) / len(group),
                    "offset_mean": sum(r["final_offset"] for r in group) / len(group),
                    "offset_max": max(r["final_offset"] for r in group),
                    "seed_list": [r["seed"] for r in group],
                    "finals": [round(x, 1) for x in finals],
                    "steps_per_s": sum(r["steps_per_s"] for r in group) / len(group),
                }
            )
    return rows


def write_rows_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    import csv

    lists = ("seed_list", "finals")
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[k for k in rows[0] if k not in lists] + list(lists))
        w.writeheader()
        for r in rows:
            w.writerow({**r, **{k: " ".join(map(str, r[k])) for k in lists}})


def rows_table(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| env | config | seeds | final return [95% CI] | AUC [95% CI] | solved | reached | iterations | offset (mean / max) | per-seed final |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['env']} | {r['config']} | {r['seeds']} | {r['final_mean']:.1f} [{r['final_lo']:.1f}, {r['final_hi']:.1f}] "
            f"| {r['auc_mean']:.1f} [{r['auc_lo']:.1f}, {r['auc_hi']:.1f}] | {r['solved']}/{r['seeds']} "
            f"| {r['reached']}/{r['seeds']} | {r['iterations_mean']:.1f} | {r['offset_mean']:.2f} / {r['offset_max']:.2f} "
            f"| {' '.join(map(str, r['finals']))} |"
        )
    return lines


def cmd_summary(args: argparse.Namespace) -> int:
    out = Path(args.out)
    runs = load_runs(out)
    selection = [r for r in runs if r["seed"] in SELECTION_SEEDS]
    heldout = [r for r in runs if r["seed"] not in SELECTION_SEEDS]
    if not selection:
        print("no finished runs yet", file=sys.stderr)
        return 1
    rows = summary_rows(selection)
    write_rows_csv(out / "summary.csv", rows)
    lines = [
        "# Dual-COIN triggers x offsets (the coin_defaults experiment)",
        "",
        "Final return: mean of the last 10 training episodes; mean over seeds with a 95% percentile-bootstrap CI.",
        "AUC: average over env steps of the latest episode return. `solved`: seeds with final return >= "
        + ", ".join(f"{THRESHOLDS[e]:g} ({e})" for e in BUDGETS)
        + ". `reached`: seeds whose mean of 10 consecutive returns reached that level at some "
        "point within the budget (it may have fallen back by the end; the defaults were chosen "
        "on `solved`).",
        "",
        "## Seeds 0-4 (the seeds the defaults were chosen on)",
        "",
        *rows_table(rows),
    ]
    if heldout:
        held_rows = summary_rows(heldout)
        write_rows_csv(out / "summary_heldout.csv", held_rows)
        lines += [
            "",
            "## Held-out seeds (run after the choice; not pooled with seeds 0-4)",
            "",
            *rows_table(held_rows),
        ]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(out, selection)
    return 0


def plot(out: Path, runs: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    panels = (
        ("TorchRL DQNLoss", lambda c: "/all-action" not in c),
        ("all-action loss, w = 1 (0.1)", lambda c: "/all-action" in c and "-w0.3" not in c),
        ("all-action loss, w = 0.3 (the default's)", lambda c: c.endswith("-w0.3")),
    )
    for env, budget in BUDGETS.items():
        # one panel per loss form: TorchRL's DQNLoss, the all-action regression at w = 1, 0.3
        fig, axes = plt.subplots(1, len(panels), figsize=(19, 5), sharey=True)
        grid = torch.linspace(0, budget, 101)
        for ax, (title, in_panel) in zip(axes, panels):
            for cfg in CONFIGS:
                if not in_panel(cfg):
                    continue
                group = [r for r in runs if r["env_id"] == env and r["config"] == cfg]
                if not group:
                    continue
                curves = []
                for r in group:
                    s = torch.tensor(r["steps"], dtype=torch.float64)
                    v = torch.tensor(r["returns"], dtype=torch.float64)
                    idx = torch.searchsorted(s, grid.double(), right=True) - 1
                    curves.append(torch.where(idx >= 0, v[idx.clamp_min(0)], v[0]))
                c = torch.stack(curves)
                mean, std = c.mean(0), c.std(0, unbiased=False)
                name = cfg.replace("/all-action", "")
                (line,) = ax.plot(
                    grid,
                    mean,
                    label=f"{name} (n={len(group)})",
                    lw=1.2,
                    ls="--" if "/plain" in name else "-",  # dashed: the plain offset r - B
                )
                ax.fill_between(
                    grid, mean - 2 * std, mean + 2 * std, alpha=0.05, color=line.get_color()
                )
            ax.set_title(f"{env}, {title}", fontsize=9)
            ax.set_xlabel("environment steps")
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7, ncol=2)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("latest episode return (mean, 2 std over seeds)")
        fig.tight_layout()
        fig.savefig(out / f"{env}.png", dpi=110)
        plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run (or resume) the sweep")
    r.add_argument("--envs", nargs="+", default=list(BUDGETS), choices=list(BUDGETS))
    r.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    r.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--out", default=str(OUT))
    r.set_defaults(func=cmd_run)
    s = sub.add_parser("summary", help="tables and plots from the finished runs")
    s.add_argument("--out", default=str(OUT))
    s.set_defaults(func=cmd_summary)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
