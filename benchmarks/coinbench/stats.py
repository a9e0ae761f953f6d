"""Statistics for learning curves: final return, area under the curve, bootstrap CIs, IQM.

Examples:
    >>> area_under_curve([10, 30], [1.0, 3.0], total_steps=40)  # 10 steps at 1, then 30 at 3
    2.5
    >>> final_return([1.0, 2.0, 3.0, 4.0], last=2)
    3.5
    >>> iqm([1.0, 2.0, 3.0, 100.0])
    2.5
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

__all__ = [
    "area_under_curve",
    "bootstrap_ci",
    "final_return",
    "iqm",
    "steps_to_threshold",
]


def final_return(returns: Sequence[float], last: int = 10) -> float:
    """Mean return of the last ``last`` episodes (``nan`` when no episode ended)."""
    tail = list(returns)[-last:]
    return sum(tail) / len(tail) if tail else float("nan")


def area_under_curve(steps: Sequence[int], returns: Sequence[float], total_steps: int) -> float:
    """Average over env steps ``1..total_steps`` of the return of the episode each step belongs to.

    An episode that ends at step ``s_i`` covers the steps after the previous end
    up to ``s_i``; steps after the last end (an unfinished episode) take the last
    return. Normalised by ``total_steps``, so the result is in return units.
    """
    if not len(steps):
        return float("nan")
    area, prev_step = 0.0, 0
    for s, r in zip(steps, returns):
        s = min(int(s), total_steps)
        area += r * (s - prev_step)
        prev_step = s
    area += returns[-1] * (total_steps - prev_step)
    return area / total_steps


def steps_to_threshold(
    steps: Sequence[int], returns: Sequence[float], threshold: float, window: int = 10
) -> float:
    """First env step at which the mean of the last ``window`` returns reaches ``threshold``
    (``inf`` if never)."""
    acc: list[float] = []
    for s, r in zip(steps, returns):
        acc.append(r)
        tail = acc[-window:]
        if len(tail) == window and sum(tail) / window >= threshold:
            return float(s)
    return math.inf


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean: the mean of the middle 50% (rliable's aggregate), with
    fractional weights at the quartile boundaries."""
    x = sorted(float(v) for v in values if not math.isnan(float(v)))
    n = len(x)
    if n == 0:
        return float("nan")
    lo, hi = 0.25 * n, 0.75 * n
    total, weight = 0.0, 0.0
    for i, v in enumerate(x):
        w = max(0.0, min(i + 1, hi) - max(i, lo))
        total += w * v
        weight += w
    return total / weight


def bootstrap_ci(
    values: Sequence[float],
    *,
    statistic: str = "mean",
    confidence: float = 0.95,
    resamples: int = 2000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile-bootstrap CI ``(estimate, low, high)`` of the mean or IQM.

    Examples:
        >>> est, lo, hi = bootstrap_ci([1.0, 2.0, 3.0, 4.0, 5.0])
        >>> est, lo <= est <= hi
        (3.0, True)
    """
    x = torch.tensor([float(v) for v in values], dtype=torch.float64)
    x = x[~torch.isnan(x)]
    if x.numel() == 0:
        return (float("nan"),) * 3
    if statistic not in ("mean", "iqm"):
        raise ValueError(f"bootstrap_ci: statistic must be 'mean' or 'iqm', got {statistic!r}.")
    fn = (lambda t: float(t.mean())) if statistic == "mean" else (lambda t: iqm(t.tolist()))
    est = fn(x)
    if x.numel() == 1:
        return est, est, est
    gen = torch.Generator().manual_seed(seed)
    idx = torch.randint(x.numel(), (resamples, x.numel()), generator=gen)
    samples = x[idx]
    if statistic == "mean":
        stats = samples.mean(-1)
    else:
        stats = torch.tensor([iqm(row.tolist()) for row in samples])
    alpha = (1 - confidence) / 2
    lo = float(torch.quantile(stats, alpha))
    hi = float(torch.quantile(stats, 1 - alpha))
    return est, lo, hi
