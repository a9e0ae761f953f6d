"""Running the sweep: one run in a fresh process (:func:`run_one`), a pool of them over the
plan, and a lock file so that two sweeps never write one folder at once."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import platform
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from coinbench.planner import Plan, plan_sweep
from coinbench.protocol import (
    ENVS,
    LAST_EPISODES,
    LOSSES,
    STRATEGIES,
    SuiteError,
    check_env,
    make_config,
)
from coinbench.report import fmt as _fmt
from coinbench.stats import final_return

__all__ = ["machine_info", "read_eval_csv", "run_one", "run_sweep"]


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
    from torchrl_coin.results import write_episode_csv

    write_episode_csv(path, steps, returns, value_column="eval_return")


def read_eval_csv(path: str | os.PathLike) -> tuple[list[int], list[float]]:
    """Reads an ``env_step,eval_return`` CSV written by :func:`run_one`."""
    from torchrl_coin.results import read_episode_csv

    return read_episode_csv(path, value_column="eval_return")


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
        "loss": job["loss"],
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


def _quick_worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def run_sweep(
    out: str | os.PathLike,
    envs: Sequence[str] = tuple(ENVS),
    strategies: Sequence[str] = tuple(STRATEGIES),
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    *,
    losses: Sequence[str] = tuple(LOSSES),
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
        losses=losses,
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
            losses=losses,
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
