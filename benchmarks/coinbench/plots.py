"""The suite's plots: per env (training and evaluation curves), per env across the value-based
family, and the normalised aggregate. One colour per strategy; solid ``dqn``, dashed
``all-action``."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coinbench.protocol import ALL_STRATEGIES, ENVS, LAST_EPISODES, LOSSES, VALUE_FAMILY_PAIRS

__all__ = ["plot_aggregate", "plot_all", "plot_env", "plot_value_family", "smoothed_on_grid"]

LINESTYLE = {"dqn": "-", "all-action": "--"}


def smoothed_on_grid(
    steps: Sequence[int], returns: Sequence[float], grid: np.ndarray
) -> np.ndarray:
    """The trailing mean of the last ``LAST_EPISODES`` returns
    (:func:`torchrl_coin.results.smooth`) as of each grid step (NaN before the first end)."""
    from torchrl_coin.results import smooth

    if not len(steps):
        return np.full(len(grid), np.nan)
    sm = smooth(returns, LAST_EPISODES)
    k = np.searchsorted(np.asarray(steps, dtype=float), grid, side="right")  # episodes ended
    return np.where(k > 0, sm[np.maximum(k - 1, 0)], np.nan)


def _band(ax, x, curves, label, color=None, ls="-"):
    import warnings

    c = np.asarray(curves, dtype=float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns before the first end
        mean = np.nanmean(c, axis=0)
        std = np.nanstd(c, axis=0, ddof=1) if c.shape[0] > 1 else np.zeros_like(mean)
    line = ax.plot(x, mean, label=label, lw=1.3, color=color, ls=ls)[0]
    ax.fill_between(x, mean - 2 * std, mean + 2 * std, alpha=0.12, color=line.get_color())
    return line


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("plots need matplotlib: pip install 'torchrl-coin[bench]'") from err
    return plt


def _colour(strategy: str) -> str:
    return f"C{list(ALL_STRATEGIES).index(strategy) % 10}"


def plot_env(out: Path, env: str, cells: Mapping[tuple[str, str, str], Sequence[Any]]) -> Path:
    """``<env>.png``: smoothed training returns and greedy evaluations, mean +-2 std over seeds."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for strategy in ALL_STRATEGIES:
        for loss in LOSSES:
            group = cells.get((env, strategy, loss))
            if not group:
                continue
            budget = max(int(r["settings"]["total_steps"]) for r in group)
            grid = np.linspace(0, budget, 101)
            label = f"{strategy} / {loss} (n={len(group)})"
            style = {"color": _colour(strategy), "ls": LINESTYLE[loss]}
            curves = [smoothed_on_grid(r["steps"], r["returns"], grid) for r in group]
            _band(ax1, grid, curves, label, **style)
            ev = [r for r in group if r["eval_steps"]]
            if ev:
                xs = sorted({s for r in ev for s in r["eval_steps"]})
                mat = [
                    [dict(zip(r["eval_steps"], r["eval_returns"])).get(x, np.nan) for x in xs]
                    for r in ev
                ]
                _band(ax2, np.asarray(xs, dtype=float), mat, label, **style).set_marker(".")
    for ax in (ax1, ax2):
        ax.axhline(ENVS[env]["threshold"], color="grey", lw=0.8, ls=":")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    ax1.set_ylabel(f"training return (trailing mean of {LAST_EPISODES} episodes)")
    ax2.set_ylabel("greedy evaluation return")
    ax1.set_title(f"{env}: training, mean +-2 std over seeds", fontsize=9)
    ax2.set_title(f"{env}: evaluation, mean +-2 std over seeds", fontsize=9)
    ax1.legend(fontsize=6)
    fig.tight_layout()
    path = out / f"{env}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_value_family(
    out: Path, env: str, cells: Mapping[tuple[str, str, str], Sequence[Any]]
) -> Path:
    """``<env>_value_family.png``: one panel per value-based variant, without and with COIN
    (smoothed training returns, mean +-2 std over seeds)."""
    plt = _pyplot()
    pairs = list(VALUE_FAMILY_PAIRS.items())
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 3.8), sharey=True)
    for ax, (variant, (base, coin)) in zip(axes, pairs):
        for strategy, colour in ((base, "tab:blue"), (coin, "tab:red")):
            for loss in LOSSES:
                group = cells.get((env, strategy, loss))
                if not group:
                    continue
                budget = max(int(r["settings"]["total_steps"]) for r in group)
                grid = np.linspace(0, budget, 101)
                curves = [smoothed_on_grid(r["steps"], r["returns"], grid) for r in group]
                label = f"{strategy} / {loss} (n={len(group)})"
                _band(ax, grid, curves, label, color=colour, ls=LINESTYLE[loss])
        ax.axhline(ENVS[env]["threshold"], color="grey", lw=0.8, ls=":")
        ax.set_title(f"{env}: {variant}", fontsize=9)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel(f"training return (trailing mean of {LAST_EPISODES} episodes)")
    fig.tight_layout()
    path = out / f"{env}_value_family.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_aggregate(
    out: Path, agg: Sequence[Mapping[str, Any]], envs: Mapping[str, Sequence[str]]
) -> Path:
    """``aggregate.png``: normalised IQM of AUC and of final return per strategy and loss
    form, with 95% CIs."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.5 * len(agg) + 1.6), sharey=True)
    names = [f"{a['strategy']} / {a['loss']}" for a in agg]
    for ax, key, title in zip(axes, ("iqm_auc", "iqm_final"), ("AUC", "final return")):
        for i, a in enumerate(agg):
            ax.plot(
                [a[f"{key}_lo"], a[f"{key}_hi"]],
                [i, i],
                lw=6,
                alpha=0.5,
                solid_capstyle="butt",
                color=_colour(a["strategy"]),
            )
            ax.plot([a[key]], [i], "k|", ms=12)
        ax.set_yticks(range(len(names)), names)
        ax.axvline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_xlabel(f"IQM normalised {title}")
        ax.grid(alpha=0.3, axis="x")
    counts = ", ".join(f"{loss}: {len(e)} envs" for loss, e in envs.items())
    fig.suptitle(f"Aggregate per loss form ({counts}; 95% stratified bootstrap CI)", fontsize=9)
    fig.tight_layout()
    path = out / "aggregate.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_all(
    out: Path,
    cells: Mapping[tuple[str, str, str], Sequence[Any]],
    family: Sequence[Mapping[str, Any]],
    aggregated: tuple[Sequence[Mapping[str, Any]], Mapping[str, Sequence[str]]],
) -> dict[str, Path]:
    """Every plot of a summary; returns file name -> path."""
    written = {}
    for env in ENVS:
        if any(k[0] == env for k in cells):
            written[f"{env}.png"] = plot_env(out, env, cells)
        if any(f["env"] == env for f in family):
            written[f"{env}_value_family.png"] = plot_value_family(out, env, cells)
    if aggregated[0]:
        written["aggregate.png"] = plot_aggregate(out, *aggregated)
    return written
