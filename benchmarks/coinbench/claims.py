"""The paper's claims judged from per-seed AUCs, per loss form, and COIN's effect within each
value-based variant (criteria: the docstring of :mod:`coinbench.protocol`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from coinbench.protocol import (
    CLAIM_MIN_SEEDS,
    CLAIMS,
    COIN_VARIANTS,
    ENVS,
    LOSSES,
    PAPER_BASELINES,
    PAR_MARGIN,
    STRATEGIES,
    VALUE_FAMILY,
    VALUE_FAMILY_PAIRS,
)
from coinbench.report import digits as _digits
from coinbench.report import fmt as _fmt
from coinbench.stats import CONFIDENCE, RESAMPLES, bootstrap_ci, bootstrap_diff_ci
from coinbench.summary import cells_of, run_scores

__all__ = ["ClaimResult", "claim_verdict", "compare_value_family", "judge_claims", "loss_pairs"]


@dataclass
class ClaimResult:
    """The verdict on one paper claim, with the numbers behind it."""

    verdict: str
    """``"reproduced"``, ``"not reproduced"`` or ``"not enough runs"``."""
    comparisons: dict[str, tuple[float, float, float]]
    """baseline -> ``(mean AUC difference COIN - baseline, CI low, CI high)``."""
    reference: str
    """The baseline(s) the criterion used (``"all"`` or the best one's name)."""
    detail: str


def claim_verdict(
    claim: str,
    coin: Sequence[float],
    baselines: Mapping[str, Sequence[float]],
    *,
    margin: float,
    min_seeds: int = CLAIM_MIN_SEEDS,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> ClaimResult:
    """Judges a claim from per-seed AUCs (the criterion of the module docstring).

    Args:
        claim: ``"more"`` (more sample-efficient than every baseline) or ``"par"``
            (within ``+-margin`` of the best baseline).
        coin: COIN's per-seed AUCs.
        baselines: baseline name -> per-seed AUCs (the paper's baselines).
        margin: the "on par" equivalence margin in AUC units.
    """
    if claim not in ("more", "par"):
        raise ValueError(f"claim_verdict: claim must be 'more' or 'par', got {claim!r}")
    if not baselines:
        raise ValueError("claim_verdict: no baselines given")
    coin = [float(v) for v in coin if not math.isnan(float(v))]
    clean = {k: [float(v) for v in vs if not math.isnan(float(v))] for k, vs in baselines.items()}
    comps = {
        k: bootstrap_diff_ci(coin, vs, confidence=confidence, resamples=resamples, seed=seed)
        for k, vs in clean.items()
    }
    short = [k for k, vs in clean.items() if len(vs) < min_seeds]
    if len(coin) < min_seeds or short:
        who = (["COIN"] if len(coin) < min_seeds else []) + short
        return ClaimResult(
            "not enough runs",
            comps,
            "all" if claim == "more" else "-",
            f"fewer than {min_seeds} seeds: {', '.join(who)}",
        )
    if claim == "more":
        losing = [k for k, (_, lo, _) in comps.items() if not lo > 0]
        verdict = "not reproduced" if losing else "reproduced"
        detail = (
            f"CI of the AUC difference not above 0 vs {', '.join(losing)}"
            if losing
            else "CI of the AUC difference above 0 vs every baseline"
        )
        return ClaimResult(verdict, comps, "all", detail)
    best = max(clean, key=lambda k: sum(clean[k]) / len(clean[k]))
    _, lo, hi = comps[best]
    inside = -margin <= lo and hi <= margin
    detail = (
        f"CI of the AUC difference vs {best} [{lo:.4g}, {hi:.4g}] "
        f"{'inside' if inside else 'not inside'} +-{margin:.4g}"
    )
    return ClaimResult("reproduced" if inside else "not reproduced", comps, best, detail)


def _diff_text(ci: tuple[float, float, float], n_coin: int, n_base: int, digits: int) -> str:
    if not n_coin or not n_base:
        return f"(n={n_base}): no runs to compare"
    m, lo, hi = ci
    return f"(n={n_base}): {_fmt(m, digits)} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def loss_pairs(mine: Sequence[str], theirs: Sequence[str]) -> list[tuple[str, str]]:
    """Which loss forms to compare: each of ``mine`` with the same loss form where ``theirs``
    has it, else with each of ``theirs`` (a mixed-loss comparison, for folders from before
    the loss axis); with nothing of ``mine``, each of ``theirs`` with itself.

    Examples:
        >>> loss_pairs(["all-action"], ["dqn"])
        [('all-action', 'dqn')]
        >>> loss_pairs(["dqn", "all-action"], ["dqn", "all-action"])
        [('dqn', 'dqn'), ('all-action', 'all-action')]
    """
    order = [x for x in LOSSES if x in mine], [x for x in LOSSES if x in theirs]
    mine, theirs = order
    if not mine:
        return [(x, x) for x in theirs]
    out = []
    for m in mine:
        out += [(m, m)] if m in theirs or not theirs else [(m, t) for t in theirs]
    return out


def _protocol(coin_loss: str, base_loss: str) -> str:
    if coin_loss == base_loss:
        return "same loss"
    return f"mixed losses (COIN {coin_loss}, baselines {base_loss})"


def judge_claims(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per env, COIN variant and loss form: the paper's claim and its verdict.

    COIN is compared with the baselines of its loss form; where the folder has none of
    that form, with those it has, and ``protocol`` says the losses differ.
    """
    cells = cells_of(runs)

    def aucs(env: str, strategy: str, loss: str) -> list[float]:
        return [run_scores(r)["auc"] for r in cells.get((env, strategy, loss), [])]

    def losses_of(env: str, strategies: Sequence[str]) -> list[str]:
        return [x for x in LOSSES if any((env, s, x) in cells for s in strategies)]

    rows = []
    for env, claim in CLAIMS.items():
        margin = PAR_MARGIN * (ENVS[env]["threshold"] - ENVS[env]["random"])
        base_losses = losses_of(env, PAPER_BASELINES)
        d = _digits(env)
        for variant in COIN_VARIANTS:
            for coin_loss, base_loss in loss_pairs(losses_of(env, [variant]), base_losses):
                coin = aucs(env, variant, coin_loss)
                base = {b: aucs(env, b, base_loss) for b in PAPER_BASELINES}
                shift = aucs(env, "reward-shift", base_loss)
                greedy = aucs(env, "greedy", coin_loss)
                res = claim_verdict(claim, coin, base, margin=margin)
                comps = "; ".join(
                    f"{b} {_diff_text(res.comparisons[b], len(coin), len(base[b]), d)}"
                    for b in PAPER_BASELINES
                )
                c = bootstrap_ci(coin, confidence=CONFIDENCE, resamples=RESAMPLES)
                rows.append(
                    {
                        "env": env,
                        "claim": "more sample-efficient" if claim == "more" else "on par",
                        "coin_variant": variant,
                        "loss": coin_loss,
                        "baseline_loss": base_loss,
                        "protocol": _protocol(coin_loss, base_loss),
                        "verdict": res.verdict,
                        "coin_seeds": len(coin),
                        "coin_auc": c[0],
                        "coin_auc_lo": c[1],
                        "coin_auc_hi": c[2],
                        "reference": res.reference,
                        "margin": margin if claim == "par" else math.nan,
                        "auc_difference_vs_baselines": comps,
                        "vs_reward_shift": _diff_text(
                            bootstrap_diff_ci(coin, shift), len(coin), len(shift), d
                        ),
                        "vs_greedy": _diff_text(
                            bootstrap_diff_ci(coin, greedy), len(coin), len(greedy), d
                        ),
                        "detail": res.detail,
                    }
                )
    return rows


def compare_value_family(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per env, value-based variant and loss pairing with runs: COIN minus
    epsilon-greedy.

    For each pair of :data:`~coinbench.protocol.VALUE_FAMILY_PAIRS`: mean AUC and final
    return of each side and the difference (with COIN - without) with a 95%
    percentile-bootstrap CI, the two sides with the same loss form where both have it
    (else :func:`loss_pairs`' mixed pairing, said in ``protocol``). ``effect``: ``"COIN
    better"`` / ``"COIN worse"`` when the AUC difference's CI excludes 0, ``"no clear
    difference"`` otherwise, ``"not enough runs"`` below ``CLAIM_MIN_SEEDS`` seeds on a side.
    """
    cells = cells_of(runs)
    family_envs = {k[0] for k in cells if k[1] in VALUE_FAMILY}
    rows = []
    for env in ENVS:
        for variant, (base, coin) in VALUE_FAMILY_PAIRS.items():
            if base in STRATEGIES and coin in STRATEGIES and env not in family_envs:
                continue  # vanilla DQN only where the folder holds value-family runs
            coin_losses = [x for x in LOSSES if (env, coin, x) in cells]
            base_losses = [x for x in LOSSES if (env, base, x) in cells]
            for coin_loss, base_loss in loss_pairs(coin_losses, base_losses):
                b = [run_scores(r) for r in cells.get((env, base, base_loss), [])]
                c = [run_scores(r) for r in cells.get((env, coin, coin_loss), [])]
                row: dict[str, Any] = {
                    "env": env,
                    "variant": variant,
                    "without_coin": base,
                    "with_coin": coin,
                    "loss_without": base_loss,
                    "loss_with": coin_loss,
                    "protocol": _protocol(coin_loss, base_loss),
                    "seeds_without": len(b),
                    "seeds_with": len(c),
                }
                for key in ("auc", "final"):
                    xb = [x[key] for x in b]
                    xc = [x[key] for x in c]
                    row[f"{key}_without"] = sum(xb) / len(xb) if xb else math.nan
                    row[f"{key}_with"] = sum(xc) / len(xc) if xc else math.nan
                    diff = bootstrap_diff_ci(xc, xb)
                    row[f"{key}_diff"], row[f"{key}_diff_lo"], row[f"{key}_diff_hi"] = diff
                if min(len(b), len(c)) < CLAIM_MIN_SEEDS:
                    row["effect"] = "not enough runs"
                elif row["auc_diff_lo"] > 0:
                    row["effect"] = "COIN better"
                elif row["auc_diff_hi"] < 0:
                    row["effect"] = "COIN worse"
                else:
                    row["effect"] = "no clear difference"
                rows.append(row)
    return rows
