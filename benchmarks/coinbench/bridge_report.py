"""The bridge benchmark's measurements, claims and outputs: per-panel summaries, the Section
4.3 claims against the criteria of :mod:`coinbench.bridge`, each panel's returns table
(``<panel>_episodes.csv.gz``) and plot, and ``summary.md``."""

from __future__ import annotations

import csv
import gzip
import os

import torch

from coinbench.bridge import (
    BLOCK,
    DEGRADE_THRESHOLD,
    NEW_OPTIMAL_RETURN,
    OPTIMAL_RETURN,
    REACH_FRACTION,
    REACH_WINDOW,
    SEEDS_TO_REACH,
    SMOOTH,
    Config,
    Panel,
)
from coinbench.report import SMOKE_TEST

__all__ = ["evaluate_claims", "first_reach", "panel_summary", "plot_panel", "summary_markdown"]


def _moving_fraction(hit: torch.Tensor, window: int) -> torch.Tensor:
    """Fraction of hits in the trailing ``window`` episodes, ``[..., E]`` (NaN before ``window``)."""
    c = torch.cumsum(hit.double(), -1)
    out = torch.full_like(c, float("nan"))
    out[..., window - 1] = c[..., window - 1]
    out[..., window:] = c[..., window:] - c[..., :-window]
    return out / window


def first_reach(returns: torch.Tensor, target: float, start: int = 0) -> list[int | None]:
    """Per seed: the first episode (1-based) ``>= start + REACH_WINDOW`` at which the
    trailing-100 fraction of episodes with return ``target`` is >= 0.5, or ``None``."""
    frac = _moving_fraction(returns[..., start:] == target, REACH_WINDOW)
    out = []
    for row in frac:
        idx = (row >= REACH_FRACTION).nonzero()
        out.append(int(idx[0]) + 1 + start if idx.numel() else None)
    return out


def panel_summary(panel: Panel, cfg: Config, returns: torch.Tensor) -> list[dict]:
    """One row per strategy of a panel's ``[K, S, E]`` returns (``E`` a multiple of
    ``BLOCK``)."""
    if returns.shape[-1] % BLOCK:
        raise ValueError(
            f"panel_summary: {returns.shape[-1]} episodes in panel {panel.name!r}, not a "
            f"multiple of the {BLOCK}-episode block; use a multiple of {BLOCK} episodes."
        )
    rows = []
    for k, name in enumerate(cfg.strategies):
        r = returns[k].double()  # [S, E]
        last = r[:, -BLOCK:].mean(-1)
        blocks = r.reshape(r.shape[0], -1, BLOCK).mean(-1).mean(0)  # seed-mean per block
        reach = first_reach(r, OPTIMAL_RETURN)
        row = {
            "panel": panel.name,
            "strategy": name,
            "last1000_mean": float(last.mean()),
            "last1000_std": float(last.std(unbiased=False)),
            "all_mean": float(r.mean()),
            "optimal_goal_frac_last1000": float((r[:, -BLOCK:] == OPTIMAL_RETURN).double().mean()),
            "seeds_reaching_optimum": sum(x is not None for x in reach),
            "episodes_to_optimum": ";".join("-" if x is None else str(x) for x in reach),
            "best_block_mean": float(blocks.max()),
            "last_block_mean": float(blocks[-1]),
            "degradation": float(blocks.max() - blocks[-1]),
        }
        if panel.nonstationary:
            new = first_reach(r, NEW_OPTIMAL_RETURN, start=cfg.switch_at_episode)
            row["seeds_reaching_new_optimum"] = sum(x is not None for x in new)
            row["episodes_to_new_optimum"] = ";".join("-" if x is None else str(x) for x in new)
            row["new_goal_frac_last1000"] = float(
                (r[:, -BLOCK:] == NEW_OPTIMAL_RETURN).double().mean()
            )
        rows.append(row)
    return rows


def _median(xs: list[int | None]) -> float | None:
    v = sorted(x for x in xs if x is not None)
    return float(v[len(v) // 2]) if v else None


def evaluate_claims(panels: dict[str, dict], cfg: Config) -> list[dict]:
    """The claims of Section 4.3 against the criteria in :mod:`coinbench.bridge`'s docstring."""
    out = []
    by = {p: {r["strategy"]: r for r in v["summary"]} for p, v in panels.items()}

    def reach_by(row, limit):
        eps = [None if x == "-" else int(x) for x in row["episodes_to_optimum"].split(";")]
        return sum(x is not None and x <= limit for x in eps)

    if "h15_det" in by:
        rows = by["h15_det"]
        counts = {s: reach_by(r, 6000) for s, r in rows.items()}
        others = [s for s in rows if s != "eps-greedy"]
        ok = all(counts[s] >= SEEDS_TO_REACH for s in others) and (
            counts.get("eps-greedy", 0) < SEEDS_TO_REACH
        )
        out.append(
            {
                "claim": "a",
                "panel": "h15_det",
                "statement": "H=15 det: every strategy but eps-greedy finds the optimum "
                "within 6,000 episodes",
                "criterion": ">= 3/5 seeds reach the optimum (>= 50% of 100 episodes at +30) "
                "by episode 6,000 for every strategy except eps-greedy, < 3/5 for eps-greedy",
                "measured": ", ".join(f"{s}: {c}/5" for s, c in counts.items()),
                "reproduced": ok,
            }
        )
    if "h15_stoch" in by:
        rows = by["h15_stoch"]
        d_opt, d_coin = rows["optimistic"]["degradation"], rows["coin"]["degradation"]
        ok = d_opt >= DEGRADE_THRESHOLD and d_coin < DEGRADE_THRESHOLD
        out.append(
            {
                "claim": "b",
                "panel": "h15_stoch",
                "statement": "H=15 stoch: optimistic init degrades as learning goes on, COIN does not",
                "criterion": "degradation (best minus last 1,000-episode block of the seed-mean "
                f"return) >= {DEGRADE_THRESHOLD} for optimistic, < {DEGRADE_THRESHOLD} for COIN",
                "measured": ", ".join(
                    f"{s}: {r['best_block_mean']:.2f} -> {r['last_block_mean']:.2f} "
                    f"(-{r['degradation']:.2f})"
                    for s, r in rows.items()
                ),
                "reproduced": ok,
            }
        )
    for claim, name in (("c", "h31_det"), ("d", "h31_stoch")):
        if name not in by:
            continue
        rows = by[name]
        ranked = sorted(rows, key=lambda s: -rows[s]["all_mean"])
        ok = set(ranked[:2]) == {"optimistic", "coin"}
        out.append(
            {
                "claim": claim,
                "panel": name,
                "statement": f"H=31 {name.split('_')[1]}: optimistic init and COIN ahead",
                "criterion": "optimistic and COIN have the two highest mean returns over all "
                "episodes",
                "measured": ", ".join(f"{s}: {rows[s]['all_mean']:.2f}" for s in ranked),
                "reproduced": ok,
            }
        )
    for claim, name in (("e", "ns7_det"), ("f", "ns7_stoch")):
        if name not in by:
            continue
        rows = by[name]
        counts = {s: r["seeds_reaching_new_optimum"] for s, r in rows.items()}
        ok = counts.get("coin", 0) >= SEEDS_TO_REACH and all(
            c < SEEDS_TO_REACH for s, c in counts.items() if s != "coin"
        )
        out.append(
            {
                "claim": claim,
                "panel": name,
                "statement": f"non-stationary H=7 {name.split('_')[1]}: only COIN reaches the "
                "new optimum (+40)",
                "criterion": "after the switch at episode 5,000: COIN >= 3/5 seeds reach the new "
                "optimum (>= 50% of 100 episodes at +40), every other strategy < 3/5",
                "measured": ", ".join(
                    f"{s}: {c}/5 (median episode {_median([None if x == '-' else int(x) for x in rows[s]['episodes_to_new_optimum'].split(';')])})"
                    for s, c in counts.items()
                ),
                "reproduced": ok,
            }
        )
    return out


def write_panel_returns(path: str, panel: Panel, cfg: Config, returns: torch.Tensor) -> None:
    """``episode,strategy,seed,return`` of every copy of a panel, gzipped (a table of many
    runs, indexed by episode; one run's ``env_step,episode_return`` CSV is
    :func:`torchrl_coin.results.write_episode_csv`)."""
    with gzip.open(path, "wt", newline="", compresslevel=9) as f:
        w = csv.writer(f)
        w.writerow(["episode", "strategy", "seed", "return"])
        K, S, _E = returns.shape
        for k in range(K):
            for s in range(S):
                vals = returns[k, s].tolist()
                name = cfg.strategies[k]
                for e, v in enumerate(vals):
                    w.writerow([e + 1, name, s, int(v) if float(v).is_integer() else f"{v:.4g}"])


def plot_panel(path: str, panel: Panel, cfg: Config, returns: torch.Tensor) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from torchrl_coin.results import smooth

    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = torch.arange(1, returns.shape[-1] + 1)
    for k, name in enumerate(cfg.strategies):
        sm = smooth(returns[k].double().numpy(), SMOOTH)  # [S, E]
        m, sd = sm.mean(0), sm.std(0)
        ax.plot(x, m, label=name, lw=1.2)
        ax.fill_between(x, m - 2 * sd, m + 2 * sd, alpha=0.15)
    if panel.nonstationary:
        ax.axvline(cfg.switch_at_episode, color="k", ls=":", lw=1)
    kind = "stoch." if panel.slip_prob > 0 else "det."
    title = f"({panel.claim}) {'non-stationary ' if panel.nonstationary else ''}bridge H={panel.H}, {kind}"
    ax.set_title(title)
    ax.set_xlabel("episode")
    ax.set_ylabel(f"return ({SMOOTH}-episode moving average)")
    ax.legend(fontsize=8, ncol=3, loc="lower right")
    ax.text(
        0.01, 0.01, f"mean and 2 std over {cfg.seeds} seeds", transform=ax.transAxes, fontsize=7
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _write_panel(args) -> None:
    out, panel, cfg, ret = args
    write_panel_returns(os.path.join(out, f"{panel.name}_episodes.csv.gz"), panel, cfg, ret)
    plot_panel(os.path.join(out, f"{panel.name}.png"), panel, cfg, ret)


def summary_markdown(by_panel: dict, claims: list[dict], info: dict) -> str:
    """``summary.md``; ``claims`` empty for a ``--quick`` run (a smoke test, not a verdict)."""
    lines = ["# Bridge benchmark (COIN paper, Figure 2)", ""]
    lines += [f"Command: `{info['command'].strip()}`", ""]
    lines += [
        f"Machine: {info['machine']}. {info['workers']} worker process(es).",
        f"Total: {info['result_env_steps']:,} env steps up to each copy's last episode "
        f"({info['total_env_steps']:,} computed, riders and finished copies included) in "
        f"{info['run_seconds']:.1f} s of runs ({info['result_env_steps_per_second']:,.0f} "
        f"env steps/s; {info['env_steps_per_second']:,.0f} computed); "
        f"{info['cpu_seconds_of_runs']:.1f} s CPU in the runs; "
        f"{info['total_seconds_with_outputs']:.1f} s including CSV/PNG outputs.",
        "",
        "Criteria (fixed before the first run): see the docstring of `benchmarks/coinbench/bridge.py`; "
        f"a seed reaches an optimum when >= {REACH_FRACTION:.0%} of its last {REACH_WINDOW} "
        f"episodes end there; a strategy when >= {SEEDS_TO_REACH} of the seeds do.",
        "",
        "## Claims",
        "",
    ]
    if not claims:
        lines += [
            f"Not judged: {SMOKE_TEST} (--quick: fewer episodes and seeds than the criteria need)."
        ]
    else:
        lines += [
            "| claim | statement | criterion | measured | reproduced |",
            "|---|---|---|---|---|",
        ]
    for c in claims:
        lines.append(
            f"| {c['claim']} | {c['statement']} | {c['criterion']} | {c['measured']} | "
            f"{'yes' if c['reproduced'] else '**no**'} |"
        )
    lines += ["", "## Summary per panel and strategy", ""]
    lines += [
        "last 1000: mean return over the last 1,000 episodes (mean ± std over seeds); all: mean "
        "over all episodes; opt. frac: share of last-1,000 episodes at +30; reach: seeds "
        "reaching the optimum (episode per seed); degr.: best minus last 1,000-episode block.",
        "",
    ]
    for name, v in by_panel.items():
        ns = "seeds_reaching_new_optimum" in v["summary"][0]
        lines += [f"### {name}", ""]
        head = "| strategy | last 1000 | all | opt. frac | reach +30 | degr. |"
        sep = "|---|---|---|---|---|---|"
        if ns:
            head += " reach +40 after switch | +40 frac last 1000 |"
            sep += "---|---|"
        lines += [head, sep]
        for r in v["summary"]:
            row = (
                f"| {r['strategy']} | {r['last1000_mean']:.2f} ± {r['last1000_std']:.2f} | "
                f"{r['all_mean']:.2f} | {r['optimal_goal_frac_last1000']:.2f} | "
                f"{r['seeds_reaching_optimum']}/5 ({r['episodes_to_optimum']}) | "
                f"{r['degradation']:.2f} |"
            )
            if ns:
                row += (
                    f" {r['seeds_reaching_new_optimum']}/5 ({r['episodes_to_new_optimum']}) | "
                    f"{r['new_goal_frac_last1000']:.2f} |"
                )
            lines.append(row)
        lines += ["", f"![{name}]({name}.png)", ""]
    return "\n".join(lines) + "\n"
