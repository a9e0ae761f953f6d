"""The sweep's plan: every job of env x strategy x loss form x seed, in order, and which are
still to run (a run is finished when its JSON exists)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coinbench.protocol import (
    ALL_STRATEGIES,
    ENVS,
    LOSSES,
    QUICK,
    SETTINGS_BEFORE,
    SuiteError,
    _check_names,
    budgets,
    job_settings,
    legacy_run_name,
    recorded_loss,
    run_name,
)

__all__ = ["Plan", "finished_meta_path", "plan_sweep"]


@dataclass
class Plan:
    """What a sweep will do: every job in order, and which of them are still to run."""

    jobs: list[dict[str, Any]]
    todo: list[dict[str, Any]]
    done: list[str] = field(default_factory=list)


def _comparable(settings: Mapping[str, Any]) -> dict[str, Any]:
    """Settings as JSON stores them (tuples become lists), for comparing with a finished run."""
    return json.loads(json.dumps(dict(settings)))


def finished_meta_path(runs: Path, env_id: str, strategy: str, loss: str, seed: int) -> Path | None:
    """The JSON of the finished run of this job, or ``None``.

    The job's own name first; else a run from before the loss axis
    (:func:`~coinbench.protocol.legacy_run_name`) whose recorded loss is this job's.
    """
    path = runs / f"{run_name(env_id, strategy, loss, seed)}.json"
    if path.exists():
        return path
    legacy = runs / f"{legacy_run_name(env_id, strategy, seed)}.json"
    if legacy.exists():
        try:
            settings = json.loads(legacy.read_text())["settings"]
        except (OSError, ValueError, KeyError) as err:
            raise SuiteError(
                f"{legacy}: unreadable finished run ({err}); delete it to redo"
            ) from err
        if recorded_loss(settings) == loss:
            return legacy
    return None


def plan_sweep(
    out: str | os.PathLike,
    envs: Sequence[str],
    strategies: Sequence[str],
    seeds: Sequence[int],
    *,
    losses: Sequence[str] = tuple(LOSSES),
    budget_scale: float = 1.0,
    budget_overrides: Mapping[str, int] | None = None,
    quick: bool = False,
) -> Plan:
    """Orders the jobs seed-major, then env, then strategy, then loss; skips finished runs.

    A finished run whose recorded settings differ from what this sweep would run (another
    budget, say) raises :class:`~coinbench.protocol.SuiteError`: results of two setups are
    never mixed in one folder.
    """
    envs = _check_names("env(s)", envs, list(ENVS))
    strategies = _check_names("strategy(ies)", strategies, list(ALL_STRATEGIES))
    losses = _check_names("loss form(s)", losses, list(LOSSES))
    seeds = list(dict.fromkeys(int(s) for s in seeds))
    if not seeds:
        raise SuiteError("no seeds chosen")
    steps = (
        {e: QUICK["budget"] for e in envs}
        if quick
        else budgets(envs, scale=budget_scale, overrides=budget_overrides)
    )
    out = Path(out)
    jobs, todo, done = [], [], []
    for seed in seeds:
        for env in envs:
            for strategy in strategies:
                for loss in losses:
                    name = run_name(env, strategy, loss, seed)
                    settings = job_settings(env, strategy, seed, steps[env], loss=loss, quick=quick)
                    job = {
                        "name": name,
                        "out": str(out),
                        "strategy": strategy,
                        "loss": loss,
                        "settings": settings,
                        "suite": {
                            "budget": steps[env],
                            "budget_scale": 1.0 if quick else budget_scale,
                            "budget_override": env in (budget_overrides or {}),
                            "threshold": ENVS[env]["threshold"],
                            "quick": quick,
                        },
                    }
                    jobs.append(job)
                    meta_path = finished_meta_path(out / "runs", env, strategy, loss, seed)
                    if meta_path is not None:
                        _check_same_setup(meta_path, settings)
                        done.append(meta_path.stem)
                    else:
                        todo.append(job)
    return Plan(jobs=jobs, todo=todo, done=done)


def _check_same_setup(meta_path: Path, settings: Mapping[str, Any]) -> None:
    try:
        stored = json.loads(meta_path.read_text())["settings"]
    except (OSError, ValueError, KeyError) as err:
        raise SuiteError(
            f"{meta_path}: unreadable finished run ({err}); delete it to redo"
        ) from err
    want = _comparable(settings)
    stored = {**SETTINGS_BEFORE, **stored, "loss": recorded_loss(stored)}
    if "terminal_correction" in stored:  # a run from before DQNConfig spelled it terminal
        correction = stored.pop("terminal_correction")
        if stored.get("terminal") is None and correction is not None:
            stored["terminal"] = "closed-form" if correction else "plain"
    if want.get("loss") == "dqn":
        # DQNLoss never reads the all-action weight: runs of any weight are the same job
        want.pop("other_actions_weight", None)
    diff = {k: (stored.get(k), v) for k, v in want.items() if stored.get(k) != v}
    if diff:
        shown = ", ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in diff.items())
        raise SuiteError(
            f"{meta_path} was run with other settings ({shown}); use another --out for "
            "another setup"
        )
