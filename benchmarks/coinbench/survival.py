"""Survival statistics of "time to the first optimal episode" with censoring, and paired shares.

A run that never reaches the optimum is *censored* at its budget: it did not find it
within that many steps, which is not the same as finding it at the last step. The
log-rank test compares two arms' time-to-event curves with censoring; the Kaplan-Meier
estimate gives the share that has found it by each step. Seeds are paired across arms
(the same seed gives the same environment and network initialisation), so a difference of
shares gets a bootstrap CI over seeds, resampling pairs.

Examples:
    >>> times = [100, 200, None, 400]  # None: never, censored at the budget
    >>> kaplan_meier(times, budget=1000)[-1]  # (step, share found by then)
    (400, 0.75)
    >>> round(logrank([10, 20, 30, 40], [None, None, None, 50], budget=100)[1], 4) < 0.05
    True
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["kaplan_meier", "logrank", "paired_share_diff_ci"]


def _events(times: Sequence[int | None], budget: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.array([budget if x is None else x for x in times], dtype=float)
    e = np.array([x is not None for x in times], dtype=bool)
    if np.any(t > budget) or np.any(t < 0):
        raise ValueError(f"survival: event times must lie in [0, {budget}], got {list(times)!r}.")
    return t, e


def kaplan_meier(times: Sequence[int | None], budget: int) -> list[tuple[int, float]]:
    """The share of runs that have found it by each event step (1 - the KM survival).

    ``times`` holds each run's step of the event, ``None`` where it never happened
    (censored at ``budget``)."""
    t, e = _events(times, budget)
    out: list[tuple[int, float]] = []
    surv = 1.0
    for step in np.unique(t[e]):
        at_risk = np.sum(t >= step)
        d = np.sum((t == step) & e)
        surv *= 1.0 - d / at_risk
        out.append((int(step), float(1.0 - surv)))
    return out


def logrank(a: Sequence[int | None], b: Sequence[int | None], budget: int) -> tuple[float, float]:
    """The two-sample log-rank test: ``(chi2 statistic, p-value)``; ``nan`` without events.

    Runs of arm ``a`` and arm ``b`` with their event steps (``None``: censored at
    ``budget``)."""
    ta, ea = _events(a, budget)
    tb, eb = _events(b, budget)
    steps = np.unique(np.concatenate([ta[ea], tb[eb]]))
    if steps.size == 0:
        return math.nan, math.nan
    o_minus_e = 0.0
    var = 0.0
    for s in steps:
        na, nb = np.sum(ta >= s), np.sum(tb >= s)
        da, db = np.sum((ta == s) & ea), np.sum((tb == s) & eb)
        n, d = na + nb, da + db
        if n < 2:
            continue
        o_minus_e += da - d * na / n
        var += d * (na / n) * (nb / n) * (n - d) / (n - 1)
    if var <= 0:
        return math.nan, math.nan
    chi2 = o_minus_e**2 / var
    # chi-square with 1 degree of freedom: p = erfc(sqrt(chi2 / 2))
    return float(chi2), float(math.erfc(math.sqrt(chi2 / 2.0)))


def paired_share_diff_ci(
    a: Sequence[bool],
    b: Sequence[bool],
    *,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``share(a) - share(b)`` over paired seeds, with a percentile-bootstrap CI that
    resamples seeds (pairs). Returns ``(estimate, low, high)``.

    Examples:
        >>> est, lo, hi = paired_share_diff_ci([True] * 8 + [False] * 2, [False] * 10)
        >>> est, lo > 0
        (0.8, True)
    """
    return paired_mean_diff_ci(
        [float(v) for v in a],
        [float(v) for v in b],
        confidence=confidence,
        resamples=resamples,
        seed=seed,
    )


def paired_mean_diff_ci(
    a: Sequence[float],
    b: Sequence[float],
    *,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``mean(a - b)`` over paired seeds (``a[i]`` and ``b[i]`` from the same seed), with a
    percentile-bootstrap CI that resamples seeds (pairs). Returns ``(estimate, low, high)``.

    Examples:
        >>> est, lo, hi = paired_mean_diff_ci([-110.0, -120.0, -115.0], [-200.0, -150.0, -180.0])
        >>> est, lo > 0
        (61.666666666666664, True)
    """
    x = np.asarray(a, dtype=float)
    y = np.asarray(b, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size == 0:
        raise ValueError(
            "paired_mean_diff_ci: a and b must be equally long, non-empty, one per seed; "
            f"got {len(x)} and {len(y)}."
        )
    d = x - y
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, d.size, size=(resamples, d.size))
    boots = d[idx].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boots, [alpha, 1.0 - alpha])
    return float(d.mean()), float(lo), float(hi)
