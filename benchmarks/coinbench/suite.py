"""The six-domain DQN benchmark of the COIN paper (Section 5.2, Figure 3): env x strategy x seed.

Run ``python benchmarks/dqn_suite.py run [--envs ...] [--strategies ...] [--seeds 0 1 2 3 4]
[--workers 2] [--out DIR] [--budget-scale X] [--budget ENV=STEPS] [--quick]`` and
``python benchmarks/dqn_suite.py summary [--out DIR]`` (or ``torchrl-coin bench ...``).

Everything below was fixed before any result of this suite was seen.

**Setup.** One DQN config per env (:data:`ENVS`, :data:`COMMON`), the same for every
strategy (:data:`STRATEGIES`); nothing is tuned per env or per strategy. Budgets are
env steps of training; every ``budget / 20`` steps the greedy policy is evaluated on
5 fresh episodes (not counted in the budget).

**Runs.** Each run writes ``runs/<env>__<strategy>__<seed>.csv`` (``env_step,
episode_return`` of every training episode), ``..._eval.csv`` (``env_step,
eval_return``: mean greedy return of each evaluation) and, last, ``....json`` (its
settings, final return, COIN iterations and offset, wall time, steps/s, machine). A
run whose JSON exists is finished and never redone; one without (killed mid-way)
is redone from the start. The todo list is seed-major, then env, then strategy, so
a sweep stopped early has whole seeds of every pair. Two runs at a time, each in a
fresh ``spawn`` process (``max_tasks_per_child=1``) with one torch thread.

**Statistics** (per env and strategy, over seeds):

- *AUC*: :func:`~coinbench.stats.area_under_curve` of the training return
  curve (average over env steps of the return of the episode each step belongs
  to; in return units).
- *final return*: mean of the last 10 training episodes.
- mean and 95% percentile-bootstrap CI over seeds (2,000 resamples) of both.
- *steps to threshold*: first env step at which the mean of the last 10 training
  returns reaches the env's threshold (:data:`ENVS`), per seed; the median over
  seeds (seeds that never reach it count as infinite) and how many reached it.
- *aggregate over envs* (as rliable does): each run's AUC and final return are
  normalised per env as ``(score - low) / (high - low)``, ``low`` = the mean return
  of a uniformly random policy (100 episodes, :func:`random_policy_return`),
  ``high`` = the env's success threshold (so 1.0 = "solved" level; above 1 is
  possible); the interquartile mean over all runs of all envs, with a 95%
  *stratified* bootstrap CI (seeds resampled within each env). Only envs in which
  every strategy in the summary has at least one run enter the aggregate.

**Paper claims** (one row per env and COIN variant in ``claims.csv``; the paper
reports dual-COIN more sample-efficient on CartPole, LunarLander, MountainCar and
MultiRoom and on par on Acrobot and Empty-Random-6x6, against epsilon-greedy,
Boltzmann and Optimistic (norm.) = :data:`PAPER_BASELINES`):

- Let ``D_b`` be the 95% percentile-bootstrap CI (2,000 resamples, the seeds of the
  two strategies resampled independently) of ``mean AUC(COIN) - mean AUC(b)``.
- *more sample-efficient* is **reproduced** iff ``D_b`` lies entirely above 0 for
  every paper baseline ``b``.
- *on par* is **reproduced** iff ``D_b*`` lies entirely inside ``[-delta, +delta]``
  for the best paper baseline ``b*`` (highest mean AUC), with ``delta`` = 10% of
  the env's normalisation range, ``0.1 * (high - low)`` (an equivalence margin: a
  wide CI that merely contains 0 is not "on par").
- Otherwise **not reproduced**; **not enough runs** when COIN or any paper baseline
  has fewer than 3 seeds in that env. The reward-shift baseline is reported next to
  it but is not part of the paper's claim.

Both COIN variants are judged: ``dual-coin`` (this package's defaults: one COIN
iteration, the reference bonus rule, the terminal-consistent offset and
``AllActionDQNLoss`` with weight 0.3 on the untaken actions) and ``dual-coin-plain`` (the same with the paper's ``r - B``). The
baselines train with TorchRL's ``DQNLoss`` (``DQNConfig(loss="auto")``).

**Plots.** One PNG per env: left, the training return smoothed per seed as the
trailing mean of the last 10 episodes, read on 101 evenly spaced env steps, then
the mean over seeds with a band of +-2 standard deviations over seeds (as Figure
3); right, the greedy evaluation returns, mean +-2 std over seeds. ``aggregate.png``:
the normalised IQMs with their CIs.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import io
import json
import math
import multiprocessing as mp
import os
import platform
import sys
import tempfile
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "ALL_STRATEGIES",
    "CLAIMS",
    "COMMON",
    "ENVS",
    "PAPER_BASELINES",
    "QUICK",
    "STRATEGIES",
    "VALUE_FAMILY",
    "VALUE_FAMILY_PAIRS",
    "ClaimResult",
    "bootstrap_diff_ci",
    "claim_verdict",
    "compare_value_family",
    "job_settings",
    "load_runs",
    "main",
    "normalise",
    "plan_sweep",
    "random_policy_return",
    "run_name",
    "run_one",
    "run_sweep",
    "stratified_iqm_ci",
    "write_summary",
]

#: default output folder (relative to the current directory, as the other benchmarks)
DEFAULT_OUT = os.path.join("benchmarks", "results", "dqn_suite")

#: DQN settings shared by every env and strategy. ``frames_per_batch=4`` with one
#: update per frame is the authors' update ratio (one gradient step per env step),
#: done 4 at a time: 2.2x faster than ``frames_per_batch=1`` (see
#: ``benchmarks/results/throughput/coin_vs_egreedy_cartpole_fpb4.txt``).
COMMON: dict[str, Any] = {
    "hidden": (256, 256),
    "gamma": 0.99,
    "lr": 1e-3,
    "batch_size": 32,
    "buffer_size": 100_000,
    "learning_starts": 1_000,
    "frames_per_batch": 4,
    "updates_per_frame": 1.0,
    "eval_episodes": 5,
}

#: evaluations of the greedy policy per run (``eval_every = budget // EVALS_PER_RUN``,
#: rounded down to a multiple of ``frames_per_batch``)
EVALS_PER_RUN = 20

#: The per-env table: training budget (env steps), success threshold (for "steps to
#: threshold" and the normalisation's ``high``), the random-policy return (the
#: normalisation's ``low``; :func:`random_policy_return`, 100 episodes, seeds 0-99,
#: measured 24.96, -500, -191.0, -200, 0.218, 0.0022: Acrobot and MountainCar never
#: reach the goal at random, so their time limits give -500 and -200) and what to
#: install. Fixed before any result.
ENVS: dict[str, dict[str, Any]] = {
    "CartPole-v1": {"budget": 50_000, "threshold": 475.0, "random": 25.0, "extra": None},
    "Acrobot-v1": {"budget": 50_000, "threshold": -100.0, "random": -500.0, "extra": None},
    "LunarLander-v3": {
        "budget": 150_000,
        "threshold": 200.0,
        "random": -191.0,
        "extra": "box2d",
    },
    "MountainCar-v0": {"budget": 100_000, "threshold": -110.0, "random": -200.0, "extra": None},
    "MiniGrid-Empty-Random-6x6-v0": {
        "budget": 50_000,
        "threshold": 0.9,
        "random": 0.22,
        "extra": "minigrid",
    },
    "MiniGrid-MultiRoom-N2-S4-v0": {
        "budget": 100_000,
        "threshold": 0.5,
        "random": 0.002,
        "extra": "minigrid",
    },
}

#: the package default of the all-action loss's weight on untaken actions, written into
#: every COIN job's settings so that a finished run of another weight is never taken for
#: one of this default (runs before the setting existed had 1.0: see :data:`SETTINGS_BEFORE`)
COIN_OTHER_ACTIONS_WEIGHT: float = 0.3

#: strategy name -> ``DQNConfig`` fields (everything else from :data:`COMMON` and the defaults)
STRATEGIES: dict[str, dict[str, Any]] = {
    "egreedy": {"strategy": "egreedy"},
    "boltzmann": {"strategy": "boltzmann"},
    "optimistic-norm": {"strategy": "optimistic-norm"},
    "reward-shift": {"strategy": "reward-shift"},
    "dual-coin": {
        "strategy": "dual-coin",
        "terminal_correction": True,
        "other_actions_weight": COIN_OTHER_ACTIONS_WEIGHT,
    },
    "dual-coin-plain": {
        "strategy": "dual-coin",
        "terminal_correction": False,
        "other_actions_weight": COIN_OTHER_ACTIONS_WEIGHT,
    },
}

#: job settings added after runs were first written, with the value those runs had: a
#: finished run whose JSON lacks the key is compared as if it held this value
SETTINGS_BEFORE: dict[str, Any] = {"other_actions_weight": 1.0}

#: issue 8's value-family variants, each with and without dual-COIN (epsilon-greedy
#: without): Double DQN + 3-step returns, and prioritized replay. Not part of the
#: six-domain default; run them into their own folder (``--out .../value_family``),
#: next to ``egreedy`` and ``dual-coin`` (vanilla DQN without and with COIN).
VALUE_FAMILY: dict[str, dict[str, Any]] = {
    "egreedy-double-n3": {"strategy": "egreedy", "double_dqn": True, "n_steps": 3},
    "dual-coin-double-n3": {
        "strategy": "dual-coin",
        "terminal_correction": True,
        "other_actions_weight": COIN_OTHER_ACTIONS_WEIGHT,
        "double_dqn": True,
        "n_steps": 3,
    },
    "egreedy-per": {"strategy": "egreedy", "prioritized": True},
    "dual-coin-per": {
        "strategy": "dual-coin",
        "terminal_correction": True,
        "other_actions_weight": COIN_OTHER_ACTIONS_WEIGHT,
        "prioritized": True,
    },
}

#: issue 8's comparisons: value-based variant -> (strategy without COIN, with COIN)
VALUE_FAMILY_PAIRS: dict[str, tuple[str, str]] = {
    "vanilla DQN": ("egreedy", "dual-coin"),
    "Double DQN + 3-step": ("egreedy-double-n3", "dual-coin-double-n3"),
    "prioritized replay": ("egreedy-per", "dual-coin-per"),
}

#: every strategy name the suite knows (the six-domain default is :data:`STRATEGIES`)
ALL_STRATEGIES: dict[str, dict[str, Any]] = {**STRATEGIES, **VALUE_FAMILY}

#: the paper's baselines (Section 5.2); reward shift comes from the authors' code
PAPER_BASELINES = ("egreedy", "boltzmann", "optimistic-norm")
#: the COIN variants whose claims are judged
COIN_VARIANTS = ("dual-coin", "dual-coin-plain")
#: the paper's claim per env: "more" sample-efficient or "par"
CLAIMS: dict[str, str] = {
    "CartPole-v1": "more",
    "Acrobot-v1": "par",
    "LunarLander-v3": "more",
    "MountainCar-v0": "more",
    "MiniGrid-Empty-Random-6x6-v0": "par",
    "MiniGrid-MultiRoom-N2-S4-v0": "more",
}
#: seeds per cell needed for a verdict
CLAIM_MIN_SEEDS = 3
#: the "on par" equivalence margin, as a fraction of ``threshold - random``
PAR_MARGIN = 0.1
CONFIDENCE = 0.95
RESAMPLES = 2000
#: episodes in the final return, the steps-to-threshold window and the plots' smoothing
LAST_EPISODES = 10

#: ``--quick``: a smoke test of every pair, not a measurement
QUICK: dict[str, Any] = {
    "budget": 300,
    "learning_starts": 100,
    "eval_episodes": 1,
    "seeds": (0,),
}

_EXIT_OK, _EXIT_FAILED, _EXIT_USAGE = 0, 1, 2


class SuiteError(ValueError):
    """Bad input to the suite (unknown names, missing extras, a clash with finished runs)."""


# ------------------------------------------------------------------ names and settings
def run_name(env_id: str, strategy: str, seed: int) -> str:
    """The file stem of one run: ``<env>__<strategy>__<seed>``."""
    return f"{env_id}__{strategy}__{seed}"


def _check_names(kind: str, names: Sequence[str], valid: Sequence[str]) -> list[str]:
    names = list(names)
    bad = [n for n in names if n not in valid]
    if bad:
        raise SuiteError(f"unknown {kind} {bad}; valid: {', '.join(valid)}")
    if not names:
        raise SuiteError(f"no {kind} chosen; valid: {', '.join(valid)}")
    return list(dict.fromkeys(names))


def budgets(
    envs: Sequence[str], *, scale: float = 1.0, overrides: Mapping[str, int] | None = None
) -> dict[str, int]:
    """Training budget of each env: ``ENVS[env]["budget"] * scale``, or the override.

    Budgets are rounded to a multiple of ``frames_per_batch`` (at least
    ``4 * frames_per_batch``).
    """
    if not (scale > 0 and math.isfinite(scale)):
        raise SuiteError(f"budget scale must be a positive number, got {scale!r}")
    overrides = dict(overrides or {})
    if overrides:
        _check_names("env(s) in --budget", list(overrides), list(ENVS))
    fpb = COMMON["frames_per_batch"]
    out = {}
    for env in envs:
        steps = overrides.get(env, ENVS[env]["budget"] * scale)
        steps = max(4 * fpb, round(steps / fpb) * fpb)
        out[env] = steps
    return out


def job_settings(
    env_id: str, strategy: str, seed: int, budget: int, *, quick: bool = False
) -> dict[str, Any]:
    """The ``DQNConfig`` keyword arguments of one run (JSON-friendly but for ``hidden``)."""
    settings: dict[str, Any] = dict(COMMON)
    settings.update(env_id=env_id, seed=seed, total_steps=budget, num_threads=1)
    fpb = COMMON["frames_per_batch"]
    settings["eval_every"] = max(fpb, budget // EVALS_PER_RUN // fpb * fpb)
    if quick:
        settings["learning_starts"] = QUICK["learning_starts"]
        settings["eval_episodes"] = QUICK["eval_episodes"]
        settings["eval_every"] = budget  # one evaluation, at the end
    settings.update(ALL_STRATEGIES[strategy])
    return settings


def _comparable(settings: Mapping[str, Any]) -> dict[str, Any]:
    """Settings as JSON stores them (tuples become lists), for comparing with a finished run."""
    return json.loads(json.dumps(dict(settings)))


def make_config(settings: Mapping[str, Any]):
    """A validated ``DQNConfig`` from :func:`job_settings` (clear error on unknown fields)."""
    import dataclasses

    from torchrl_coin.training import DQNConfig

    known = {f.name for f in dataclasses.fields(DQNConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise SuiteError(
            f"DQNConfig has no field(s) {unknown}: this torchrl_coin is older than the suite."
        )
    kwargs = dict(settings)
    kwargs["hidden"] = tuple(kwargs["hidden"])
    cfg = DQNConfig(**kwargs)
    try:
        cfg.validate()
    except ValueError as err:
        raise SuiteError(str(err)) from err
    return cfg


def check_env(env_id: str) -> None:
    """Creates and closes ``env_id`` once; raises :class:`SuiteError` saying what to install."""
    extra = ENVS.get(env_id, {}).get("extra")
    try:
        import gymnasium as gym

        if env_id.startswith("MiniGrid-"):
            import minigrid  # noqa: F401  (registers the MiniGrid ids)
        gym.make(env_id).close()
    except Exception as err:
        hint = f"`pip install {extra}` (or `pip install 'torchrl-coin[envs]'`)" if extra else ""
        raise SuiteError(
            f"cannot create {env_id!r} ({type(err).__name__}: {err})"
            + (f"; it needs {hint}" if hint else "")
        ) from err


def random_policy_return(env_id: str, episodes: int = 100) -> float:
    """Mean return of a uniformly random policy (episode ``i`` seeded with ``i``).

    How the ``"random"`` column of :data:`ENVS` was measured.
    """
    import gymnasium as gym

    if env_id.startswith("MiniGrid-"):
        import minigrid  # noqa: F401
    env = gym.make(env_id)
    total = 0.0
    for ep in range(episodes):
        env.reset(seed=ep)
        env.action_space.seed(ep)
        done, ret = False, 0.0
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret += float(r)
            done = term or trunc
        total += ret
    env.close()
    return total / episodes


def machine_info() -> dict[str, Any]:
    """Where a run ran: platform, CPU count, Python, torch and torchrl versions, threads."""
    import torch
    import torchrl

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "torch_threads": torch.get_num_threads(),
    }


# ------------------------------------------------------------------ one run
def _write_eval_csv(path: Path, steps: Sequence[int], returns: Sequence[float]) -> None:
    from torchrl_coin.results import atomic_write_text

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["env_step", "eval_return"])
    for s, r in zip(steps, returns):
        w.writerow([s, r])
    atomic_write_text(path, buf.getvalue())


def read_eval_csv(path: str | os.PathLike) -> tuple[list[int], list[float]]:
    """Reads an ``env_step,eval_return`` CSV written by :func:`run_one`."""
    steps, returns = [], []
    with Path(path).open(newline="") as fh:
        for row in csv.DictReader(fh):
            steps.append(int(float(row["env_step"])))
            returns.append(float(row["eval_return"]))
    return steps, returns


def run_one(job: Mapping[str, Any]) -> dict[str, Any]:
    """Trains one run and writes its two CSVs, then its JSON (which marks it finished).

    ``job``: ``name``, ``out``, ``settings`` (:func:`job_settings`) and ``suite`` (what
    the suite recorded about the run: budget, scale, threshold, quick). Returns the JSON.
    """
    import warnings

    os.environ.setdefault("RL_WARNINGS", "False")
    warnings.filterwarnings("ignore", category=FutureWarning)
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", message=".*target network updater.*")
    from coinbench.stats import final_return
    from torchrl_coin.results import write_episode_csv, write_json
    from torchrl_coin.training import config_dict, train_dqn

    t0 = time.perf_counter()
    cfg = make_config(job["settings"])
    runs = Path(job["out"]) / "runs"
    name = job["name"]
    # a killed sweep resumes this run from its last checkpoint (same result, see
    # tests/test_resume.py); quick runs are too short to need one
    ckpt = None if job["suite"].get("quick") else runs / f"{name}.ckpt"
    result = train_dqn(
        cfg,
        checkpoint_path=ckpt,
        checkpoint_every=10_000,
        resume=ckpt is not None and ckpt.is_file(),
    )
    eval_steps = list(getattr(result, "eval_steps", []))
    eval_returns = list(getattr(result, "eval_returns", []))
    write_episode_csv(runs / f"{name}.csv", result.episode_steps, result.episode_returns)
    _write_eval_csv(runs / f"{name}_eval.csv", eval_steps, eval_returns)
    meta = {
        "name": name,
        "env_id": cfg.env_id,
        "strategy": job["strategy"],
        "seed": cfg.seed,
        "settings": config_dict(cfg),
        "suite": dict(job["suite"]),
        "episodes": len(result.episode_returns),
        "final_return": final_return(result.episode_returns, LAST_EPISODES),
        "final_eval_return": eval_returns[-1] if eval_returns else None,
        "coin_iterations": result.iterations,
        "final_offset": result.final_offset,
        "coin_history": [list(h) for h in result.coin_history],
        "wall_time_s": result.wall_time,
        "eval_time_s": result.eval_time,
        "total_wall_s": time.perf_counter() - t0,
        "steps_per_s": result.steps_per_second,
        "resumed_at": result.resumed_at,
        "resumed_exact": result.resumed_exact,
        "machine": machine_info(),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_json(runs / f"{name}.json", meta)
    if ckpt is not None:
        ckpt.unlink(missing_ok=True)  # the JSON marks the run finished
    return meta


# ------------------------------------------------------------------ the sweep
@dataclass
class Plan:
    """What a sweep will do: every job in order, and which of them are still to run."""

    jobs: list[dict[str, Any]]
    todo: list[dict[str, Any]]
    done: list[str] = field(default_factory=list)


def plan_sweep(
    out: str | os.PathLike,
    envs: Sequence[str],
    strategies: Sequence[str],
    seeds: Sequence[int],
    *,
    budget_scale: float = 1.0,
    budget_overrides: Mapping[str, int] | None = None,
    quick: bool = False,
) -> Plan:
    """Orders the jobs seed-major, then env, then strategy; skips finished runs.

    A run is finished when its JSON exists. A finished run whose recorded settings
    differ from what this sweep would run (another budget, say) raises
    :class:`SuiteError`: results of two setups are never mixed in one folder.
    """
    envs = _check_names("env(s)", envs, list(ENVS))
    strategies = _check_names("strategy(ies)", strategies, list(ALL_STRATEGIES))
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
                name = run_name(env, strategy, seed)
                settings = job_settings(env, strategy, seed, steps[env], quick=quick)
                job = {
                    "name": name,
                    "out": str(out),
                    "strategy": strategy,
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
                meta_path = out / "runs" / f"{name}.json"
                if meta_path.exists():
                    _check_same_setup(meta_path, settings)
                    done.append(name)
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
    stored = {**SETTINGS_BEFORE, **stored}
    diff = {k: (stored.get(k), v) for k, v in want.items() if stored.get(k) != v}
    if diff:
        raise SuiteError(
            f"{meta_path} was run with other settings ({', '.join(f'{k}: {a!r} there, {b!r} now' for k, (a, b) in diff.items())}); "
            "use another --out for another setup"
        )


def _quick_worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def run_sweep(
    out: str | os.PathLike,
    envs: Sequence[str] = tuple(ENVS),
    strategies: Sequence[str] = tuple(STRATEGIES),
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    *,
    workers: int = 2,
    budget_scale: float = 1.0,
    budget_overrides: Mapping[str, int] | None = None,
    quick: bool = False,
    log=print,
) -> tuple[list[str], list[str]]:
    """Runs (or resumes) a sweep; returns ``(finished names, failed names)``.

    Bad input (names, budgets, missing extras, a clash with finished runs) raises
    :class:`SuiteError` before any training. A run that fails is reported and the
    sweep goes on. ``quick`` keeps each worker process for several runs (imports
    once); a measured sweep gives every run a fresh process.
    """
    if workers < 1:
        raise SuiteError(f"workers must be >= 1, got {workers}")
    plan = plan_sweep(
        out,
        envs,
        strategies,
        seeds,
        budget_scale=budget_scale,
        budget_overrides=budget_overrides,
        quick=quick,
    )
    for env in dict.fromkeys(j["settings"]["env_id"] for j in plan.todo):
        check_env(env)
    for job in plan.todo:
        make_config(job["settings"])  # unknown fields / strategies fail here, before training
    (Path(out) / "runs").mkdir(parents=True, exist_ok=True)
    with _SweepLock(Path(out) / "runs" / ".sweep.lock"):
        # planned again under the lock: what another sweep finished meanwhile is skipped
        plan = plan_sweep(
            out,
            envs,
            strategies,
            seeds,
            budget_scale=budget_scale,
            budget_overrides=budget_overrides,
            quick=quick,
        )
        return _execute(plan, out, workers=workers, quick=quick, log=log)


class _SweepLock:
    """``runs/.sweep.lock`` holding the pid: two sweeps never write one folder at once.

    A lock left by a process that is gone (killed sweep) is taken over.
    """

    def __init__(self, path: Path) -> None:
        self.path = path

    def __enter__(self) -> _SweepLock:
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                try:
                    pid = int(self.path.read_text().strip() or 0)
                except (OSError, ValueError):
                    pid = 0
                if pid and pid != os.getpid() and _alive(pid):
                    raise SuiteError(
                        f"another sweep (pid {pid}) is writing to {self.path.parent.parent}; "
                        f"wait for it, or remove {self.path} if it is gone"
                    ) from None
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(str(os.getpid()))
            return self
        raise SuiteError(f"cannot take the lock {self.path}")

    def __exit__(self, *exc: object) -> None:
        self.path.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _execute(
    plan: Plan, out: str | os.PathLike, *, workers: int, quick: bool, log
) -> tuple[list[str], list[str]]:
    log(
        f"dqn_suite: {len(plan.jobs)} runs, {len(plan.done)} finished, {len(plan.todo)} to do "
        f"({workers} at a time) -> {out}"
    )
    finished, failed = list(plan.done), []
    if not plan.todo:
        return finished, failed
    start = time.time()
    steps_total = sum(j["settings"]["total_steps"] for j in plan.todo)
    steps_done = 0
    pool_kwargs: dict[str, Any] = {"mp_context": mp.get_context("spawn")}
    if quick:
        pool_kwargs["initializer"] = _quick_worker_init
    else:
        pool_kwargs["max_tasks_per_child"] = 1
    with cf.ProcessPoolExecutor(max_workers=min(workers, len(plan.todo)), **pool_kwargs) as pool:
        futures = {pool.submit(_run_guarded, job): job for job in plan.todo}
        try:
            for i, fut in enumerate(cf.as_completed(futures), 1):
                job = futures[fut]
                elapsed = time.time() - start
                ok, info = fut.result()
                steps_done += job["settings"]["total_steps"]
                eta = elapsed * (steps_total - steps_done) / max(steps_done, 1)
                if ok:
                    finished.append(job["name"])
                    log(
                        f"[{i}/{len(plan.todo)}] {job['name']}: final return "
                        f"{_fmt(info['final_return'])}, {info['steps_per_s']:.0f} steps/s "
                        f"({elapsed:.0f}s, about {eta / 60:.0f} min left)"
                    )
                else:
                    failed.append(job["name"])
                    log(f"[{i}/{len(plan.todo)}] {job['name']} FAILED ({elapsed:.0f}s):\n{info}")
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return finished, failed


def _run_guarded(job: Mapping[str, Any]) -> tuple[bool, Any]:
    """``run_one`` that returns its traceback instead of raising (kept picklable)."""
    try:
        meta = run_one(job)
        return True, {k: meta[k] for k in ("final_return", "steps_per_s")}
    except Exception:
        return False, traceback.format_exc()


# ------------------------------------------------------------------ statistics
def normalise(env_id: str, score: float) -> float:
    """``(score - random) / (threshold - random)`` with the env's fixed values in :data:`ENVS`."""
    lo, hi = ENVS[env_id]["random"], ENVS[env_id]["threshold"]
    return (score - lo) / (hi - lo)


def _iqm_rows(x):
    """IQM of each row of a sorted-or-not 2-d tensor (same fractional weights as ``analysis.iqm``)."""
    import torch

    x = torch.sort(x, dim=-1).values
    n = x.shape[-1]
    i = torch.arange(n, dtype=x.dtype)
    w = torch.minimum(i + 1, torch.tensor(0.75 * n)) - torch.maximum(i, torch.tensor(0.25 * n))
    w = w.clamp_min(0.0)
    return (x * w).sum(-1) / w.sum()


def stratified_iqm_ci(
    scores: Mapping[str, Sequence[float]],
    *,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """IQM over all runs of all envs, with a stratified percentile-bootstrap CI (rliable).

    ``scores`` maps an env to its runs' (normalised) scores. Each resample draws,
    in every env independently, as many runs as it has, with replacement, and takes
    the IQM of the pooled draws. Returns ``(estimate, low, high)``; NaNs dropped.

    Examples:
        >>> est, lo, hi = stratified_iqm_ci({"a": [0.0, 1.0, 2.0, 3.0]})
        >>> est
        1.5
    """
    import torch

    from coinbench.stats import iqm

    groups = [
        torch.tensor([float(v) for v in vals if not math.isnan(float(v))], dtype=torch.float64)
        for vals in scores.values()
    ]
    groups = [g for g in groups if g.numel()]
    if not groups:
        return (math.nan, math.nan, math.nan)
    pooled = torch.cat(groups)
    est = iqm(pooled.tolist())
    if all(g.numel() == 1 for g in groups):
        return est, est, est
    gen = torch.Generator().manual_seed(seed)
    draws = [g[torch.randint(g.numel(), (resamples, g.numel()), generator=gen)] for g in groups]
    stats = _iqm_rows(torch.cat(draws, dim=1))
    alpha = (1 - confidence) / 2
    return est, float(torch.quantile(stats, alpha)), float(torch.quantile(stats, 1 - alpha))


def bootstrap_diff_ci(
    a: Sequence[float],
    b: Sequence[float],
    *,
    confidence: float = CONFIDENCE,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``mean(a) - mean(b)`` with a percentile-bootstrap CI (``a`` and ``b`` resampled
    independently). Returns ``(estimate, low, high)``.

    Examples:
        >>> est, lo, hi = bootstrap_diff_ci([10.0, 11.0, 12.0], [1.0, 2.0, 3.0])
        >>> est, lo > 0
        (9.0, True)
    """
    import torch

    x = torch.tensor([float(v) for v in a], dtype=torch.float64)
    y = torch.tensor([float(v) for v in b], dtype=torch.float64)
    x, y = x[~torch.isnan(x)], y[~torch.isnan(y)]
    if not x.numel() or not y.numel():
        return (math.nan, math.nan, math.nan)
    est = float(x.mean() - y.mean())
    gen = torch.Generator().manual_seed(seed)
    xs = x[torch.randint(x.numel(), (resamples, x.numel()), generator=gen)].mean(-1)
    ys = y[torch.randint(y.numel(), (resamples, y.numel()), generator=gen)].mean(-1)
    d = xs - ys
    alpha = (1 - confidence) / 2
    return est, float(torch.quantile(d, alpha)), float(torch.quantile(d, 1 - alpha))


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


# ------------------------------------------------------------------ loading and summary
def load_runs(out: str | os.PathLike) -> list[dict[str, Any]]:
    """Every finished run (JSON present) under ``out/runs`` with its curves.

    Adds ``steps``/``returns`` (training episodes) and ``eval_steps``/``eval_returns``.
    """
    from torchrl_coin.results import read_episode_csv

    runs = []
    for meta_path in sorted((Path(out) / "runs").glob("*.json")):
        meta = json.loads(meta_path.read_text())
        stem = meta_path.with_suffix("")
        meta["steps"], meta["returns"] = read_episode_csv(f"{stem}.csv")
        eval_path = Path(f"{stem}_eval.csv")
        meta["eval_steps"], meta["eval_returns"] = (
            read_eval_csv(eval_path) if eval_path.exists() else ([], [])
        )
        runs.append(meta)
    return runs


def _fmt(x: Any, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "nan"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def _ci(mean: Any, lo: Any, hi: Any, digits: int) -> str:
    """``mean [lo, hi]`` as the summary tables write it."""
    return f"{_fmt(mean, digits)} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def _digits(env_id: str) -> int:
    return 3 if env_id.startswith("MiniGrid-") else 1


def _cells(runs: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str], list[Mapping[str, Any]]]:
    cells: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in sorted(runs, key=lambda r: r["seed"]):
        cells.setdefault((r["env_id"], r["strategy"]), []).append(r)
    return cells


def _run_scores(r: Mapping[str, Any]) -> dict[str, float]:
    from coinbench.stats import area_under_curve, final_return, steps_to_threshold

    budget = int(r["settings"]["total_steps"])
    return {
        "auc": area_under_curve(r["steps"], r["returns"], budget),
        "final": final_return(r["returns"], LAST_EPISODES),
        "stt": steps_to_threshold(
            r["steps"], r["returns"], ENVS[r["env_id"]]["threshold"], LAST_EPISODES
        ),
        "eval_final": r["eval_returns"][-1] if r["eval_returns"] else math.nan,
    }


def summarise(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per (env, strategy) with runs: the per-env statistics of the docstring."""
    from coinbench.stats import bootstrap_ci

    rows = []
    cells = _cells(runs)
    for env in ENVS:
        for strategy in ALL_STRATEGIES:
            group = cells.get((env, strategy))
            if not group:
                continue
            sc = [_run_scores(r) for r in group]
            auc = bootstrap_ci([s["auc"] for s in sc], confidence=CONFIDENCE, resamples=RESAMPLES)
            fin = bootstrap_ci([s["final"] for s in sc], confidence=CONFIDENCE, resamples=RESAMPLES)
            stt = [s["stt"] for s in sc]
            srt = sorted(stt)
            n = len(srt)
            median = srt[n // 2] if n % 2 else (srt[n // 2 - 1] + srt[n // 2]) / 2
            evals = [s["eval_final"] for s in sc if not math.isnan(s["eval_final"])]
            rows.append(
                {
                    "env": env,
                    "strategy": strategy,
                    "seeds": n,
                    "seed_list": " ".join(str(r["seed"]) for r in group),
                    "budget": " ".join(
                        str(b) for b in sorted({int(r["settings"]["total_steps"]) for r in group})
                    ),
                    "auc_mean": auc[0],
                    "auc_lo": auc[1],
                    "auc_hi": auc[2],
                    "final_mean": fin[0],
                    "final_lo": fin[1],
                    "final_hi": fin[2],
                    "eval_final_mean": sum(evals) / len(evals) if evals else math.nan,
                    "threshold": ENVS[env]["threshold"],
                    "stt_median": median,
                    "stt_reached": sum(math.isfinite(x) for x in stt),
                    "stt_per_seed": " ".join(_fmt(x, 0) for x in stt),
                    "coin_iterations_mean": sum(r["coin_iterations"] for r in group) / n,
                    "final_offset_mean": sum(r["final_offset"] for r in group) / n,
                    "steps_per_s_mean": sum(r["steps_per_s"] for r in group) / n,
                    "auc_per_seed": " ".join(_fmt(s["auc"], _digits(env)) for s in sc),
                    "final_per_seed": " ".join(_fmt(s["final"], _digits(env)) for s in sc),
                }
            )
    return rows


def aggregate(runs: Sequence[Mapping[str, Any]]) -> tuple[list[dict[str, Any]], list[str]]:
    """Normalised IQM (stratified bootstrap CI) of AUC and final return per strategy.

    Uses the envs in which every strategy present has at least one run; returns
    the rows and those envs.
    """
    cells = _cells(runs)
    strategies = [s for s in ALL_STRATEGIES if any(k[1] == s for k in cells)]
    envs = [e for e in ENVS if strategies and all((e, s) in cells for s in strategies)]
    rows = []
    for s in strategies:
        by_env_auc, by_env_final = {}, {}
        for e in envs:
            sc = [_run_scores(r) for r in cells[(e, s)]]
            by_env_auc[e] = [normalise(e, x["auc"]) for x in sc]
            by_env_final[e] = [normalise(e, x["final"]) for x in sc]
        a = stratified_iqm_ci(by_env_auc)
        f = stratified_iqm_ci(by_env_final)
        rows.append(
            {
                "strategy": s,
                "envs": len(envs),
                "runs": sum(len(v) for v in by_env_auc.values()),
                "iqm_auc": a[0],
                "iqm_auc_lo": a[1],
                "iqm_auc_hi": a[2],
                "iqm_final": f[0],
                "iqm_final_lo": f[1],
                "iqm_final_hi": f[2],
            }
        )
    return rows, envs


def _diff_text(ci: tuple[float, float, float], n_coin: int, n_base: int, digits: int) -> str:
    if not n_coin or not n_base:
        return f"(n={n_base}): no runs to compare"
    m, lo, hi = ci
    return f"(n={n_base}): {_fmt(m, digits)} [{_fmt(lo, digits)}, {_fmt(hi, digits)}]"


def judge_claims(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per env and COIN variant: the paper's claim and its verdict with the numbers."""
    from coinbench.stats import bootstrap_ci

    cells = _cells(runs)

    def aucs(env: str, strategy: str) -> list[float]:
        return [_run_scores(r)["auc"] for r in cells.get((env, strategy), [])]

    rows = []
    for env, claim in CLAIMS.items():
        margin = PAR_MARGIN * (ENVS[env]["threshold"] - ENVS[env]["random"])
        base = {b: aucs(env, b) for b in PAPER_BASELINES}
        shift = aucs(env, "reward-shift")
        for variant in COIN_VARIANTS:
            coin = aucs(env, variant)
            res = claim_verdict(claim, coin, base, margin=margin)
            d = _digits(env)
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
                    "detail": res.detail,
                }
            )
    return rows


def compare_value_family(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per env and value-based variant with runs: COIN minus epsilon-greedy.

    For each pair of :data:`VALUE_FAMILY_PAIRS`: mean AUC and final return of each side
    and the difference (with COIN - without) with a 95% percentile-bootstrap CI
    (:func:`bootstrap_diff_ci`). ``effect``: ``"COIN better"`` / ``"COIN worse"`` when the
    AUC difference's CI excludes 0, ``"no clear difference"`` otherwise, ``"not enough
    runs"`` below :data:`CLAIM_MIN_SEEDS` seeds on a side.
    """
    cells = _cells(runs)
    rows = []
    for env in ENVS:
        for variant, (base, coin) in VALUE_FAMILY_PAIRS.items():
            if (
                base in STRATEGIES
                and coin in STRATEGIES
                and not any((env, s) in cells for s in VALUE_FAMILY)
            ):
                continue  # vanilla DQN only where the folder holds value-family runs
            b = [_run_scores(r) for r in cells.get((env, base), [])]
            c = [_run_scores(r) for r in cells.get((env, coin), [])]
            if not b and not c:
                continue
            row: dict[str, Any] = {
                "env": env,
                "variant": variant,
                "without_coin": base,
                "with_coin": coin,
                "seeds_without": len(b),
                "seeds_with": len(c),
            }
            for key in ("auc", "final"):
                xb = [x[key] for x in b]
                xc = [x[key] for x in c]
                row[f"{key}_without"] = sum(xb) / len(xb) if xb else math.nan
                row[f"{key}_with"] = sum(xc) / len(xc) if xc else math.nan
                d = bootstrap_diff_ci(xc, xb)
                row[f"{key}_diff"], row[f"{key}_diff_lo"], row[f"{key}_diff_hi"] = d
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


def _write_csv(path: Path, rows: Sequence[Mapping[str, Any]], fields: Sequence[str]) -> None:
    from torchrl_coin.results import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields))
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in fields})
    atomic_write_text(path, buf.getvalue())


def config_table() -> list[str]:
    """The fixed setup as Markdown lines (quoted by summary.md)."""
    lines = [
        "| env | budget (env steps) | eval every | threshold | random-policy return |",
        "|---|---|---|---|---|",
    ]
    for env, c in ENVS.items():
        lines.append(
            f"| {env} | {c['budget']:,} | {c['budget'] // EVALS_PER_RUN:,} | {c['threshold']:g} "
            f"| {c['random']:g} |"
        )
    common = ", ".join(f"{k}={v}" for k, v in COMMON.items())
    lines += ["", f"Shared by every env and strategy: {common}."]
    strat = "; ".join(
        f"`{k}`: " + ", ".join(f"{a}={b}" for a, b in v.items()) for k, v in ALL_STRATEGIES.items()
    )
    lines += ["", f"Strategies (DQNConfig fields, all other fields default): {strat}."]
    return lines


def write_summary(out: str | os.PathLike, *, plots: bool = True) -> dict[str, Path]:
    """Writes summary.md, summary.csv, claims.csv and the PNGs from the finished runs.

    Raises :class:`SuiteError` when there is no finished run. Returns the paths written.
    """
    from torchrl_coin.results import atomic_write_text

    out = Path(out)
    runs = load_runs(out)
    if not runs:
        raise SuiteError(f"no finished runs under {out / 'runs'}")
    rows = summarise(runs)
    agg, agg_envs = aggregate(runs)
    strategies_run = {r["strategy"] for r in runs}
    # the paper's claims need its baselines; a value-family folder has only epsilon-greedy
    judged = any(b in strategies_run for b in PAPER_BASELINES if b != "egreedy")
    claims = judge_claims(runs) if judged else []
    family = compare_value_family(runs) if strategies_run & set(VALUE_FAMILY) else []
    written = {
        "summary.csv": out / "summary.csv",
        "claims.csv": out / "claims.csv",
        "aggregate.csv": out / "aggregate.csv",
        "value_family.csv": out / "value_family.csv",
        "summary.md": out / "summary.md",
    }
    _write_csv(written["summary.csv"], rows, list(rows[0]))
    if claims:
        _write_csv(written["claims.csv"], claims, list(claims[0]))
    else:
        del written["claims.csv"]
    if family:
        _write_csv(written["value_family.csv"], family, list(family[0]))
    else:
        del written["value_family.csv"]
    if agg:
        _write_csv(written["aggregate.csv"], agg, list(agg[0]))
    else:
        del written["aggregate.csv"]

    quick = any(r.get("suite", {}).get("quick") for r in runs)
    title = (
        "# DQN suite: dual-COIN and baselines on six domains (paper Section 5.2)"
        if judged or not family
        else "# DQN suite: COIN across the value-based family (Double DQN, n-step, PER)"
    )
    lines = [title, ""]
    if quick:
        lines += ["**Quick mode (smoke test): tiny budgets, not a measurement.**", ""]
    lines += [
        f"{len(runs)} finished runs. Definitions and the claim criterion (fixed before any "
        "result): `benchmarks/coinbench/suite.py` docstring.",
        "",
        "## Setup",
        "",
        *config_table(),
        "",
    ]
    hours = sum(r.get("total_wall_s", r["wall_time_s"]) for r in runs) / 3600
    lines += [
        f"Run time: {hours:.2f} CPU-hours in all (sum of the runs' wall times, one core and "
        f"one torch thread each, {len(runs)} runs).",
        "",
    ]
    scales = sorted({r.get("suite", {}).get("budget_scale", 1.0) for r in runs})
    if scales != [1.0] or any(r.get("suite", {}).get("budget_override") for r in runs):
        lines += [
            f"Budgets used differ from the table (scale {scales}); see the budget column.",
            "",
        ]
    lines += [
        "## Per env and strategy",
        "",
        "AUC: average over env steps of the training episode return; final: mean of the last "
        f"{LAST_EPISODES} training episodes; both mean [95% bootstrap CI] over seeds. Steps to "
        f"threshold: first step at which the last-{LAST_EPISODES} mean reaches the threshold "
        "(median over seeds; reached/seeds). Eval: last greedy evaluation (mean over seeds).",
        "",
        "| env | strategy | seeds | budget | AUC [95% CI] | final [95% CI] | eval | steps to threshold (median, reached) | COIN iter. / offset | steps/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        d = _digits(r["env"])
        lines.append(
            f"| {r['env']} | {r['strategy']} | {r['seeds']} | {r['budget']} "
            f"| {_ci(r['auc_mean'], r['auc_lo'], r['auc_hi'], d)} "
            f"| {_ci(r['final_mean'], r['final_lo'], r['final_hi'], d)} "
            f"| {_fmt(r['eval_final_mean'], d)} "
            f"| {_fmt(r['stt_median'], 0)} ({r['stt_reached']}/{r['seeds']}) "
            f"| {r['coin_iterations_mean']:.1f} / {r['final_offset_mean']:.3g} "
            f"| {r['steps_per_s_mean']:.0f} |"
        )
    cells = _cells(runs)
    if family and not judged:  # a value-family folder: its own envs and strategies
        envs_run = {r["env_id"] for r in runs}
        wanted = [(e, s) for e in ENVS if e in envs_run for s in ALL_STRATEGIES]
        wanted = [(e, s) for e, s in wanted if s in strategies_run]
    else:
        wanted = [(e, s) for e in ENVS for s in STRATEGIES]
    missing = [f"{e} x {s}" for e, s in wanted if (e, s) not in cells]
    if missing:
        lines += ["", f"No finished run yet: {', '.join(missing)}."]
    lines += [
        "",
        "## Aggregate over envs",
        "",
        "Per-run scores normalised as (score - random) / (threshold - random); IQM over all "
        "runs of the envs below, 95% stratified bootstrap CI.",
        f"Envs: {', '.join(agg_envs) if agg_envs else 'none (no env has runs of every strategy)'}.",
        "",
        "| strategy | envs | runs | IQM normalised AUC [95% CI] | IQM normalised final [95% CI] |",
        "|---|---|---|---|---|",
    ]
    for a in agg:
        lines.append(
            f"| {a['strategy']} | {a['envs']} | {a['runs']} "
            f"| {_fmt(a['iqm_auc'], 3)} [{_fmt(a['iqm_auc_lo'], 3)}, {_fmt(a['iqm_auc_hi'], 3)}] "
            f"| {_fmt(a['iqm_final'], 3)} [{_fmt(a['iqm_final_lo'], 3)}, {_fmt(a['iqm_final_hi'], 3)}] |"
        )
    if family:
        lines += [
            "",
            "## COIN within each value-based variant",
            "",
            "Difference with COIN - without (epsilon-greedy), mean over seeds [95% bootstrap "
            "CI]; effect from the AUC difference's CI (excludes 0 or not; fewer than "
            f"{CLAIM_MIN_SEEDS} seeds a side: not enough runs).",
            "",
            "| env | variant | seeds (without / with) | AUC without / with | AUC difference [95% CI] | final without / with | final difference [95% CI] | effect |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for f in family:
            d = _digits(f["env"])
            lines.append(
                f"| {f['env']} | {f['variant']} (`{f['without_coin']}` / `{f['with_coin']}`) "
                f"| {f['seeds_without']} / {f['seeds_with']} "
                f"| {_fmt(f['auc_without'], d)} / {_fmt(f['auc_with'], d)} "
                f"| {_ci(f['auc_diff'], f['auc_diff_lo'], f['auc_diff_hi'], d)} "
                f"| {_fmt(f['final_without'], d)} / {_fmt(f['final_with'], d)} "
                f"| {_ci(f['final_diff'], f['final_diff_lo'], f['final_diff_hi'], d)} "
                f"| **{f['effect']}** |"
            )
    if not judged:
        lines += [
            "",
            "Paper claims: not judged here (no runs of the paper's baselines "
            f"{', '.join(b for b in PAPER_BASELINES if b != 'egreedy')}).",
        ]
    lines += (
        [
            "",
            "## Paper claims",
            "",
            "more sample-efficient: the 95% CI of mean AUC(COIN) - mean AUC(b) above 0 for every "
            "paper baseline b (egreedy, boltzmann, optimistic-norm); on par: that CI vs the best "
            f"paper baseline inside +-{PAR_MARGIN:g} x (threshold - random); not enough runs: "
            f"fewer than {CLAIM_MIN_SEEDS} seeds in a cell.",
            "",
            "| env | claim | COIN variant | verdict | COIN AUC [95% CI] (n) | AUC difference vs baselines [95% CI] | vs reward-shift | detail |",
            "|---|---|---|---|---|---|---|---|",
        ]
        if judged
        else []
    )
    for c in claims:
        d = _digits(c["env"])
        lines.append(
            f"| {c['env']} | {c['claim']} | {c['coin_variant']} | **{c['verdict']}** "
            f"| {_fmt(c['coin_auc'], d)} [{_fmt(c['coin_auc_lo'], d)}, {_fmt(c['coin_auc_hi'], d)}] ({c['coin_seeds']}) "
            f"| {c['auc_difference_vs_baselines']} | {c['vs_reward_shift']} | {c['detail']} |"
        )
    if plots:
        try:
            for env in ENVS:
                if any(k[0] == env for k in cells):
                    written[f"{env}.png"] = plot_env(out, env, cells)
                if any(f["env"] == env for f in family):
                    written[f"{env}_value_family.png"] = plot_value_family(out, env, cells)
            if agg:
                written["aggregate.png"] = plot_aggregate(out, agg, agg_envs)
        except ImportError as err:  # pragma: no cover - depends on the install
            lines += ["", f"Plots skipped: {err}."]
    pngs = [k for k in written if k.endswith(".png")]
    if pngs:
        lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in pngs]
    atomic_write_text(written["summary.md"], "\n".join(lines) + "\n")
    return written


# ------------------------------------------------------------------ plots
def _smoothed_on_grid(steps, returns, grid):
    """Trailing mean of the last ``LAST_EPISODES`` returns ended by each grid step (NaN before)."""
    import numpy as np

    s = np.asarray(steps, dtype=float)
    v = np.asarray(returns, dtype=float)
    if not len(s):
        return np.full(len(grid), np.nan)
    c = np.concatenate([[0.0], np.cumsum(v)])
    k = np.searchsorted(s, grid, side="right")  # episodes ended by each grid point
    lo = np.maximum(k - LAST_EPISODES, 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (c[k] - c[lo]) / (k - lo)
    out[k == 0] = np.nan
    return out


def _band(ax, x, curves, label, color=None):
    import numpy as np

    c = np.asarray(curves, dtype=float)
    with np.errstate(invalid="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(c, axis=0)
            std = np.nanstd(c, axis=0, ddof=1) if c.shape[0] > 1 else np.zeros_like(mean)
    line = ax.plot(x, mean, label=label, lw=1.3, color=color)[0]
    ax.fill_between(x, mean - 2 * std, mean + 2 * std, alpha=0.12, color=line.get_color())


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("plots need matplotlib: pip install 'torchrl-coin[plot]'") from err
    return plt


def plot_env(out: Path, env: str, cells) -> Path:
    """``<env>.png``: smoothed training returns and greedy evaluations, mean +-2 std over seeds."""
    import numpy as np

    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for strategy in ALL_STRATEGIES:
        group = cells.get((env, strategy))
        if not group:
            continue
        budget = max(int(r["settings"]["total_steps"]) for r in group)
        grid = np.linspace(0, budget, 101)
        label = f"{strategy} (n={len(group)})"
        curves = [_smoothed_on_grid(r["steps"], r["returns"], grid) for r in group]
        ls = "--" if strategy == "dual-coin-plain" else "-"
        _band(ax1, grid, curves, label)
        ax1.lines[-1].set_linestyle(ls)
        ev = [r for r in group if r["eval_steps"]]
        if ev:
            xs = sorted({s for r in ev for s in r["eval_steps"]})
            mat = [
                [dict(zip(r["eval_steps"], r["eval_returns"])).get(x, np.nan) for x in xs]
                for r in ev
            ]
            _band(ax2, np.asarray(xs, dtype=float), mat, label, color=ax1.lines[-1].get_color())
            ax2.lines[-1].set_linestyle(ls)
            ax2.lines[-1].set_marker(".")
    thr = ENVS[env]["threshold"]
    for ax in (ax1, ax2):
        ax.axhline(thr, color="grey", lw=0.8, ls=":")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    ax1.set_ylabel(f"training return (trailing mean of {LAST_EPISODES} episodes)")
    ax2.set_ylabel("greedy evaluation return")
    ax1.set_title(f"{env}: training, mean +-2 std over seeds", fontsize=9)
    ax2.set_title(f"{env}: evaluation, mean +-2 std over seeds", fontsize=9)
    ax1.legend(fontsize=7)
    fig.tight_layout()
    path = out / f"{env}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_value_family(out: Path, env: str, cells) -> Path:
    """``<env>_value_family.png``: one panel per value-based variant, without and with COIN
    (smoothed training returns, mean +-2 std over seeds)."""
    import numpy as np

    plt = _pyplot()
    pairs = list(VALUE_FAMILY_PAIRS.items())
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.2 * len(pairs), 3.8), sharey=True)
    for ax, (variant, (base, coin)) in zip(axes, pairs):
        for strategy, color in ((base, "tab:blue"), (coin, "tab:red")):
            group = cells.get((env, strategy))
            if not group:
                continue
            budget = max(int(r["settings"]["total_steps"]) for r in group)
            grid = np.linspace(0, budget, 101)
            curves = [_smoothed_on_grid(r["steps"], r["returns"], grid) for r in group]
            _band(ax, grid, curves, f"{strategy} (n={len(group)})", color=color)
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


def plot_aggregate(out: Path, agg: Sequence[Mapping[str, Any]], envs: Sequence[str]) -> Path:
    """``aggregate.png``: normalised IQM of AUC and of final return per strategy, 95% CIs."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.5 * len(agg) + 1.6), sharey=True)
    names = [a["strategy"] for a in agg]
    for ax, key, title in zip(axes, ("iqm_auc", "iqm_final"), ("AUC", "final return")):
        for i, a in enumerate(agg):
            lo, est, hi = a[f"{key}_lo"], a[key], a[f"{key}_hi"]
            ax.plot([lo, hi], [i, i], lw=6, alpha=0.5, solid_capstyle="butt")
            ax.plot([est], [i], "k|", ms=12)
        ax.set_yticks(range(len(names)), names)
        ax.axvline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_xlabel(f"IQM normalised {title}")
        ax.grid(alpha=0.3, axis="x")
    fig.suptitle(f"Aggregate over {len(envs)} envs (95% stratified bootstrap CI)", fontsize=9)
    fig.tight_layout()
    path = out / "aggregate.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ------------------------------------------------------------------ command line
def _budget_override(text: str) -> tuple[str, int]:
    env, sep, steps = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected ENV=STEPS, got {text!r}")
    try:
        n = int(steps.replace("_", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(f"steps must be an integer in {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"steps must be >= 1 in {text!r}")
    return env, n


def build_parser() -> argparse.ArgumentParser:
    """The suite's argument parser (``run`` and ``summary``)."""
    parser = argparse.ArgumentParser(
        prog="dqn_suite",
        description="Six-domain DQN benchmark (paper Section 5.2): dual-COIN vs baselines.",
    )
    sub = parser.add_subparsers(dest="cmd", metavar="COMMAND")
    r = sub.add_parser(
        "run",
        help="run (or resume) the sweep, then write the summary",
        description="Run or resume env x strategy x seed; finished runs (JSON present) are skipped.",
    )
    r.add_argument(
        "--envs", nargs="+", default=list(ENVS), help=f"default: all of {', '.join(ENVS)}"
    )
    r.add_argument(
        "--strategies",
        nargs="+",
        default=list(STRATEGIES),
        help=f"default: all of {', '.join(STRATEGIES)}; also: {', '.join(VALUE_FAMILY)} "
        "(issue 8's value-family variants, run them into their own --out)",
    )
    r.add_argument("--seeds", nargs="+", type=int, default=None, help="default: 0 1 2 3 4")
    r.add_argument("--workers", type=int, default=2, help="processes at a time (default: 2)")
    r.add_argument("--out", default=None, help=f"output folder (default: {DEFAULT_OUT})")
    r.add_argument(
        "--budget-scale",
        type=float,
        default=1.0,
        help="multiply every env's budget (default: 1; recorded in each run's JSON)",
    )
    r.add_argument(
        "--budget",
        type=_budget_override,
        action="append",
        default=[],
        metavar="ENV=STEPS",
        help="one env's budget in env steps (repeatable; overrides --budget-scale)",
    )
    r.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke test: {QUICK['budget']} steps, seed 0, every env x strategy, into a "
        "temporary folder unless --out; fails if any pair fails",
    )
    r.add_argument("--no-summary", action="store_true", help="skip the summary after the runs")
    s = sub.add_parser("summary", help="tables, claims and plots from the finished runs")
    s.add_argument("--out", default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})")
    s.add_argument("--no-plots", action="store_true", help="tables only")
    return parser


def _check_outputs(out: Path, names: Sequence[str], written: Mapping[str, Path]) -> list[str]:
    problems = []
    for name in names:
        for suffix in (".csv", "_eval.csv", ".json"):
            if not (out / "runs" / f"{name}{suffix}").is_file():
                problems.append(f"missing runs/{name}{suffix}")
        p = out / "runs" / f"{name}_eval.csv"
        if p.is_file() and not read_eval_csv(p)[0]:
            problems.append(f"no evaluation in runs/{name}_eval.csv")
    for key, path in written.items():
        if not path.is_file():
            problems.append(f"missing {key}")
    return problems


def main(argv: Sequence[str] | None = None) -> int:
    """Command line; returns 0 (ok), 1 (a run or a check failed) or 2 (bad usage)."""
    parser = build_parser()
    args = parser.parse_args(None if argv is None else list(argv))
    if args.cmd is None:
        parser.print_help()
        return _EXIT_USAGE
    try:
        if args.cmd == "summary":
            written = write_summary(args.out, plots=not args.no_plots)
            print(Path(written["summary.md"]).read_text())
            return _EXIT_OK
        return _cmd_run(args)
    except SuiteError as err:
        print(f"dqn_suite: {err}", file=sys.stderr)
        return _EXIT_USAGE
    except KeyboardInterrupt:
        print(
            "dqn_suite: interrupted (finished runs are kept; run again to resume)", file=sys.stderr
        )
        return _EXIT_FAILED


def _cmd_run(args: argparse.Namespace) -> int:
    if args.quick and (args.budget or args.budget_scale != 1.0):
        raise SuiteError("--quick has its own budgets; drop --budget/--budget-scale")
    out = args.out or (tempfile.mkdtemp(prefix="dqn_suite_quick_") if args.quick else DEFAULT_OUT)
    seeds = (
        args.seeds
        if args.seeds is not None
        else (list(QUICK["seeds"]) if args.quick else [0, 1, 2, 3, 4])
    )
    overrides = dict(args.budget)
    t0 = time.perf_counter()
    finished, failed = run_sweep(
        out,
        args.envs,
        args.strategies,
        seeds,
        workers=args.workers,
        budget_scale=args.budget_scale,
        budget_overrides=overrides,
        quick=args.quick,
    )
    code = _EXIT_FAILED if failed else _EXIT_OK
    if failed:
        print(f"dqn_suite: {len(failed)} run(s) failed: {', '.join(failed)}", file=sys.stderr)
    written: dict[str, Path] = {}
    if not args.no_summary and finished:
        written = write_summary(out)
        print(f"summary: {written['summary.md']}")
    if args.quick:
        problems = [f"run failed: {n}" for n in failed] + _check_outputs(
            Path(out), finished, written
        )
        if args.no_summary:
            problems = [
                p for p in problems if p.startswith(("run failed", "missing runs", "no eval"))
            ]
        took = time.perf_counter() - t0
        if problems:
            print("dqn_suite --quick FAILED:\n  " + "\n  ".join(problems), file=sys.stderr)
            return _EXIT_FAILED
        print(
            f"dqn_suite --quick: {len(finished)} pairs trained and written in {took:.0f}s -> {out}"
        )
    return code
