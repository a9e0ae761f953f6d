"""Statistics of learning curves and of groups of runs: final return, area under the curve,
steps to a threshold, the interquartile mean and percentile-bootstrap CIs.

The IQM is rliable's (``scipy.stats.trim_mean(x, 0.25)``: the mean of the middle 50% after
cutting ``int(0.25 * n)`` values from each end) and every CI is ``scipy.stats.bootstrap``'s
percentile interval with a fixed seed. Missing values (NaN) are dropped before either.

Examples:
    >>> area_under_curve([10, 30], [1.0, 3.0], total_steps=40)  # 10 steps at 1, then 30 at 3
    2.5
    >>> final_return([1.0, 2.0, 3.0, 4.0], last=2)
    3.5
    >>> iqm([1.0, 2.0, 3.0, 10.0, 100.0])
    5.0
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

__all__ = [
    "CONFIDENCE",
    "RESAMPLES",
    "area_under_curve",
    "bootstrap_ci",
    "bootstrap_diff_ci",
    "final_return",
    "iqm",
    "steps_to_threshold",
    "stratified_iqm_ci",
]

#: confidence level and bootstrap resamples of every interval the harness reports
CONFIDENCE = 0.95
RESAMPLES = 2000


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


def _clean(values: Sequence[float]) -> np.ndarray:
    x = np.asarray([float(v) for v in values], dtype=np.float64)
    return x[~np.isnan(x)]


def _iqm_axis(x: np.ndarray, axis: int = -1) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean as rliable defines it: ``scipy.stats.trim_mean(x, 0.25)``
    (NaNs dropped; ``nan`` when nothing is left)."""
    x = _clean(values)
    return float(_iqm_axis(x)) if x.size else math.nan


def _percentile_ci(
    groups: Sequence[np.ndarray],
    statistic: Callable[..., np.ndarray],
    *,
    confidence: float,
    resamples: int,
    seed: int,
) -> tuple[float, float]:
    """``scipy.stats.bootstrap`` percentile CI of ``statistic(*groups, axis=-1)``, each group
    resampled on its own (a one-value group always resamples to itself, so it is held fixed)."""
    from scipy.stats import bootstrap

    free = [i for i, g in enumerate(groups) if g.size > 1]
    if not free:
        est = float(statistic(*groups, axis=-1))
        return est, est

    def stat(*drawn: np.ndarray, axis: int = -1) -> np.ndarray:
        it = iter(drawn)
        full = [next(it) if i in free else g for i, g in enumerate(groups)]
        shape = np.broadcast_shapes(*(f.shape[:-1] for f in full))
        full = [np.broadcast_to(f, (*shape, f.shape[-1])) for f in full]
        return statistic(*full, axis=-1)

    res = bootstrap(
        [groups[i] for i in free],
        stat,
        n_resamples=resamples,
        confidence_level=confidence,
        method="percentile",
        vectorized=True,
        axis=-1,
        rng=np.random.default_rng(seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def bootstrap_ci(
    values: Sequence[float],
    *,
    statistic: str = "mean",
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile-bootstrap CI ``(estimate, low, high)`` of the mean or IQM.

    Examples:
        >>> est, lo, hi = bootstrap_ci([1.0, 2.0, 3.0, 4.0, 5.0])
        >>> est, lo <= est <= hi
        (3.0, True)
    """
    fns = {"mean": lambda x, axis=-1: np.mean(x, axis=axis), "iqm": _iqm_axis}
    if statistic not in fns:
        raise ValueError(
            f"bootstrap_ci: statistic must be 'mean' or 'iqm', got {statistic!r}; pass one of those."
        )
    x = _clean(values)
    if not x.size:
        return (math.nan,) * 3
    fn = fns[statistic]
    est = float(fn(x))
    lo, hi = _percentile_ci([x], fn, confidence=confidence, resamples=resamples, seed=seed)
    return est, lo, hi


def bootstrap_diff_ci(
    a: Sequence[float],
    b: Sequence[float],
    *,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``mean(a) - mean(b)`` with a percentile-bootstrap CI (``a`` and ``b`` resampled
    independently). Returns ``(estimate, low, high)``; ``nan`` when a side is empty.

    Examples:
        >>> est, lo, hi = bootstrap_diff_ci([10.0, 11.0, 12.0], [1.0, 2.0, 3.0])
        >>> est, lo > 0
        (9.0, True)
    """
    x, y = _clean(a), _clean(b)
    if not x.size or not y.size:
        return (math.nan,) * 3

    def diff(u: np.ndarray, v: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(u, axis=axis) - np.mean(v, axis=axis)

    est = float(diff(x, y))
    lo, hi = _percentile_ci([x, y], diff, confidence=confidence, resamples=resamples, seed=seed)
    return est, lo, hi


def stratified_iqm_ci(
    scores: Mapping[str, Sequence[float]],
    *,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """IQM over all runs of all groups, with a stratified percentile-bootstrap CI (as rliable).

    ``scores`` maps a group (an env) to its runs' scores. Each resample draws, in every
    group independently, as many runs as it has, with replacement, and takes the IQM of
    the pooled draws. Returns ``(estimate, low, high)``; NaNs dropped.

    Examples:
        >>> est, lo, hi = stratified_iqm_ci({"a": [0.0, 1.0, 2.0, 3.0]})
        >>> est
        1.5
    """
    groups = [g for g in (_clean(v) for v in scores.values()) if g.size]
    if not groups:
        return (math.nan,) * 3

    def pooled_iqm(*gs: np.ndarray, axis: int = -1) -> np.ndarray:
        return _iqm_axis(np.concatenate(gs, axis=-1))

    est = float(pooled_iqm(*groups))
    lo, hi = _percentile_ci(
        groups, pooled_iqm, confidence=confidence, resamples=resamples, seed=seed
    )
    return est, lo, hi
