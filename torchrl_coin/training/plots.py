"""Learning curves of DQN runs, with COIN's iterations and offset (needs matplotlib).

:func:`plot_runs` draws one smoothed return curve per run against env steps. A run
with COIN iterations gets a dotted vertical line at each iteration's env step, in the
run's colour, and its offset after each iteration on a second y axis (a step line), so
what COIN did sits beside what the agent earned.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from torchrl_coin.results import smooth

__all__ = ["RunCurve", "plot_runs"]


@dataclass
class RunCurve:
    """One run's curve: episode ends and returns, and COIN's ``(step, bonus, offset)``
    iterations (empty for the baselines)."""

    steps: Sequence[int]
    returns: Sequence[float]
    coin_history: Sequence[Sequence[float]] = field(default_factory=list)


def plot_runs(
    path: str | os.PathLike,
    runs: Mapping[str, RunCurve],
    *,
    title: str = "",
    window: int = 10,
) -> Path:
    """Writes a PNG of the runs' smoothed returns, COIN iterations and offsets.

    Args:
        path: the PNG to write (its folder is created).
        runs: label -> :class:`RunCurve`; each label is one line in the legend.

    Keyword Args:
        title: the figure's title.
        window: episodes in the trailing mean of the return curves.

    Examples:
        >>> import tempfile
        >>> from pathlib import Path
        >>> png = Path(tempfile.mkdtemp()) / "curve.png"
        >>> run = RunCurve([10, 20, 30], [1.0, 2.0, 4.0], coin_history=[[15, 0.1, 0.3]])
        >>> plot_runs(png, {"dual-coin": run}).is_file()
        True
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("plotting needs matplotlib: pip install 'torchrl-coin[plot]'") from err
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    offset_ax = None
    for i, (label, run) in enumerate(runs.items()):
        color = f"C{i % 10}"
        if len(run.steps):
            ax.plot(run.steps, smooth(list(run.returns), window), color=color, label=label)
        history = [h for h in run.coin_history if len(h) >= 3]
        if not history:
            continue
        for j, (step, _, _) in enumerate(history):
            ax.axvline(
                step,
                color=color,
                linestyle=":",
                linewidth=1,
                alpha=0.7,
                label=f"{label}: COIN iteration" if j == 0 else None,
            )
        if offset_ax is None:
            offset_ax = ax.twinx()
            offset_ax.set_ylabel("COIN offset B (after each iteration)")
        end = max([*run.steps, history[-1][0]])
        xs = [h[0] for h in history] + [end]
        ys = [h[2] for h in history] + [history[-1][2]]
        offset_ax.step(xs, ys, where="post", color=color, linestyle="--", alpha=0.8)
    ax.set_xlabel("environment steps")
    ax.set_ylabel(f"episode return (mean of last {window})")
    if title:
        ax.set_title(title)
    if runs:
        ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
