"""The six-domain DQN suite of the COIN paper (Section 5.2, Figure 3): its protocol.

env x strategy x loss form x seed. Run ``python benchmarks/dqn_suite.py run [--envs ...]
[--strategies ...] [--losses dqn all-action] [--seeds 0 1 2 3 4] [--workers 2] [--out DIR]
[--budget-scale X] [--budget ENV=STEPS] [--quick]`` and ``python benchmarks/dqn_suite.py
summary --out DIR`` from a checkout of the repository.

Everything below was fixed before any result of this suite was seen.

**Setup.** One DQN config per env (:data:`ENVS`, :data:`COMMON`), the same for every
strategy (:data:`STRATEGIES`); nothing is tuned per env or per strategy. Budgets are
env steps of training; every ``budget / 20`` steps the greedy policy is evaluated on
5 fresh episodes (not counted in the budget).

**Loss forms.** Every strategy runs with each loss form (:data:`LOSSES`): ``dqn``
(TorchRL's ``DQNLoss``) and ``all-action`` (``AllActionDQNLoss``, weight 0.3 on the
untaken actions). With ``greedy`` (greedy acting, no offset, no exploration) in the grid,
every comparison can separate what an offset adds from what the loss and greedy acting do.

**Runs.** Each run writes ``runs/<env>__<strategy>__<loss>__<seed>.csv`` (``env_step,
episode_return`` of every training episode), ``..._eval.csv`` (``env_step,
eval_return``: mean greedy return of each evaluation) and, last, ``....json`` (its
settings, final return, COIN iterations and offset, wall time, steps/s, machine). A
run whose JSON exists is finished and never redone; one without (killed mid-way)
is redone from the start. Runs written before the loss axis existed are named
``<env>__<strategy>__<seed>`` and ran with the loss their settings record (``all-action``
for ``dual-coin*``, ``dqn`` for the others): the planner takes such a run for the job of
that loss form. The todo list is seed-major, then env, then strategy, then loss, so
a sweep stopped early has whole seeds of every pair. Two runs at a time, each in a
fresh ``spawn`` process (``max_tasks_per_child=1``) with one torch thread.

**Statistics** (per env, strategy and loss form, over seeds; :mod:`coinbench.stats`,
on scipy):

- *AUC*: :func:`~coinbench.stats.area_under_curve` of the training return
  curve (average over env steps of the return of the episode each step belongs
  to; in return units).
- *final return*: mean of the last 10 training episodes.
- mean and 95% percentile-bootstrap CI over seeds (``scipy.stats.bootstrap``, 2,000
  resamples, seed 0) of both.
- *steps to threshold*: first env step at which the mean of the last 10 training
  returns reaches the env's threshold (:data:`ENVS`), per seed; the median over
  seeds (seeds that never reach it count as infinite) and how many reached it.
- *aggregate over envs* (as rliable does): each run's AUC and final return are
  normalised per env as ``(score - low) / (high - low)``, ``low`` = the mean return
  of a uniformly random policy (100 episodes, :func:`random_policy_return`),
  ``high`` = the env's success threshold (so 1.0 = "solved" level; above 1 is
  possible); the interquartile mean (rliable's: ``scipy.stats.trim_mean(x, 0.25)``) over
  all runs of all envs, with a 95% *stratified* bootstrap CI (seeds resampled within
  each env), per loss form. Only envs in which every strategy of that loss form has at
  least one run enter its aggregate.

**Paper claims** (one row per env, COIN variant and loss form in ``claims.csv``; the paper
reports dual-COIN more sample-efficient on CartPole, LunarLander, MountainCar and
MultiRoom and on par on Acrobot and Empty-Random-6x6, against epsilon-greedy,
Boltzmann and Optimistic (norm.) = :data:`PAPER_BASELINES`):

- Let ``D_b`` be the 95% percentile-bootstrap CI (2,000 resamples, the seeds of the
  two strategies resampled independently) of ``mean AUC(COIN) - mean AUC(b)``, COIN and
  ``b`` with the same loss form. Where a folder has no baseline run of COIN's loss form
  (runs from before the loss axis), the row compares with the baselines' loss form and
  says so (``protocol``: "mixed losses"): such a verdict mixes the offset with the loss.
- *more sample-efficient* is **reproduced** iff ``D_b`` lies entirely above 0 for
  every paper baseline ``b``.
- *on par* is **reproduced** iff ``D_b*`` lies entirely inside ``[-delta, +delta]``
  for the best paper baseline ``b*`` (highest mean AUC), with ``delta`` = 10% of
  the env's normalisation range, ``0.1 * (high - low)`` (an equivalence margin: a
  wide CI that merely contains 0 is not "on par").
- Otherwise **not reproduced**; **not enough runs** when COIN or any paper baseline
  has fewer than 3 seeds in that env. The reward-shift baseline is reported next to
  it, and ``greedy`` with COIN's loss form (what the offset adds to greedy acting),
  but neither is part of the paper's claim. A ``--quick`` folder is a smoke test: its
  claims are not judged.

Both COIN variants are judged: ``dual-coin`` (one COIN iteration, the reference bonus
rule, the terminal-consistent offset) and ``dual-coin-plain`` (the same with the paper's
``r - B``).

**Plots.** One PNG per env: left, the training return smoothed per seed as the
trailing mean of the last 10 episodes, read on 101 evenly spaced env steps, then
the mean over seeds with a band of +-2 standard deviations over seeds (as Figure
3); right, the greedy evaluation returns, mean +-2 std over seeds; one colour per
strategy, solid for ``dqn``, dashed for ``all-action``. ``aggregate.png``: the
normalised IQMs with their CIs.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "ALL_STRATEGIES",
    "CLAIMS",
    "COMMON",
    "ENVS",
    "LOSSES",
    "PAPER_BASELINES",
    "QUICK",
    "STRATEGIES",
    "VALUE_FAMILY",
    "VALUE_FAMILY_PAIRS",
    "SuiteError",
    "budgets",
    "check_env",
    "job_settings",
    "legacy_run_name",
    "make_config",
    "normalise",
    "random_policy_return",
    "recorded_loss",
    "run_name",
]

#: the committed results of the six-domain suite (written only when ``--out`` names it)
RESULTS_DIR = os.path.join("benchmarks", "results", "dqn_suite")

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

#: the all-action loss's weight on untaken actions in the suite (the package default); a
#: finished run of another weight is never taken for one of this weight (runs before the
#: setting existed had 1.0: see :data:`SETTINGS_BEFORE`)
COIN_OTHER_ACTIONS_WEIGHT: float = 0.3

#: loss form -> ``DQNConfig`` fields: the grid's loss axis
LOSSES: dict[str, dict[str, Any]] = {
    "dqn": {"loss": "dqn"},
    "all-action": {"loss": "all-action", "other_actions_weight": COIN_OTHER_ACTIONS_WEIGHT},
}

#: the dual-COIN settings the package defaulted to when the suite's ``dual-coin`` runs
#: were committed (one COIN iteration on stable returns, the reference code's bonus, the
#: offset starting at ``eps_b``): pinned so that those names keep their meaning
PREVIOUS_COIN_DEFAULTS: dict[str, Any] = {
    "trigger": "one-shot",
    "bonus_rule": "reference",
    "initial_fraction": None,
    "scale_basis": "reward",
    "start_basis": None,
    "start_floor": None,
    "terminal_cap": "largest",
    "terminal_ending_floor": False,
}

#: strategy name -> ``DQNConfig`` fields (the loss from :data:`LOSSES`, everything else
#: from :data:`COMMON` and the defaults)
STRATEGIES: dict[str, dict[str, Any]] = {
    "egreedy": {"strategy": "egreedy"},
    "boltzmann": {"strategy": "boltzmann"},
    "optimistic-norm": {"strategy": "optimistic-norm"},
    "reward-shift": {"strategy": "reward-shift"},
    "greedy": {"strategy": "greedy"},
    "dual-coin": {"strategy": "dual-coin", "terminal": "closed-form", **PREVIOUS_COIN_DEFAULTS},
    "dual-coin-plain": {
        "strategy": "dual-coin",
        "terminal": "plain",
        **PREVIOUS_COIN_DEFAULTS,
    },
}

#: job settings added after runs were first written, with the value those runs had: a
#: finished run whose JSON lacks the key is compared as if it held this value
SETTINGS_BEFORE: dict[str, Any] = {
    "other_actions_weight": 1.0,
    "scale_basis": "reward",
    "terminal_cap": "largest",
    "terminal_ending_floor": False,
}

#: the value-family variants, each with and without dual-COIN (epsilon-greedy without):
#: Double DQN + 3-step returns, and prioritized replay. Not part of the six-domain
#: default; run them into their own folder (``--out .../value_family``), next to
#: ``egreedy`` and ``dual-coin`` (vanilla DQN without and with COIN).
VALUE_FAMILY: dict[str, dict[str, Any]] = {
    "egreedy-double-n3": {"strategy": "egreedy", "double_dqn": True, "n_steps": 3},
    "dual-coin-double-n3": {
        "strategy": "dual-coin",
        "terminal": "closed-form",
        **PREVIOUS_COIN_DEFAULTS,
        "double_dqn": True,
        "n_steps": 3,
    },
    "egreedy-per": {"strategy": "egreedy", "prioritized": True},
    "dual-coin-per": {
        "strategy": "dual-coin",
        "terminal": "closed-form",
        **PREVIOUS_COIN_DEFAULTS,
        "prioritized": True,
    },
}

#: value-based variant -> (strategy without COIN, with COIN)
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
#: episodes in the final return, the steps-to-threshold window and the plots' smoothing
LAST_EPISODES = 10

#: ``--quick``: a smoke test of every job kind, not a measurement
QUICK: dict[str, Any] = {
    "budget": 300,
    "learning_starts": 100,
    "eval_episodes": 1,
    "seeds": (0,),
}


class SuiteError(ValueError):
    """Bad input to the suite (unknown names, missing extras, a clash with finished runs)."""


# ------------------------------------------------------------------ names and settings
def run_name(env_id: str, strategy: str, loss: str, seed: int) -> str:
    """The file stem of one run: ``<env>__<strategy>__<loss>__<seed>``."""
    return f"{env_id}__{strategy}__{loss}__{seed}"


def legacy_run_name(env_id: str, strategy: str, seed: int) -> str:
    """The file stem of a run written before the loss axis: ``<env>__<strategy>__<seed>``."""
    return f"{env_id}__{strategy}__{seed}"


def recorded_loss(settings: Mapping[str, Any]) -> str:
    """The loss form a finished run trained with, from its recorded settings.

    The recipe records the loss it resolved (``"dqn"`` or ``"all-action"``); settings
    from before the recipe recorded it are read as the rule it then had (``"auto"``:
    all-action for dual-COIN, ``DQNLoss`` for the others).
    """
    loss = settings.get("loss", "auto")
    if loss in (None, "auto"):
        return "all-action" if settings.get("strategy") == "dual-coin" else "dqn"
    return str(loss)


def default_loss(strategy: str) -> str:
    """The loss form the recipe's ``loss="auto"`` gives ``strategy`` (the suite before its
    loss axis)."""
    return recorded_loss(ALL_STRATEGIES[strategy])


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
    env_id: str,
    strategy: str,
    seed: int,
    budget: int,
    *,
    loss: str | None = None,
    quick: bool = False,
) -> dict[str, Any]:
    """The ``DQNConfig`` keyword arguments of one run (JSON-friendly but for ``hidden``).

    ``loss``: a key of :data:`LOSSES`; ``None`` takes :func:`default_loss` (what the suite
    ran before its loss axis).
    """
    loss = default_loss(strategy) if loss is None else loss
    if loss not in LOSSES:
        raise SuiteError(f"job_settings: unknown loss {loss!r}; valid: {', '.join(LOSSES)}")
    settings: dict[str, Any] = dict(COMMON)
    settings.update(env_id=env_id, seed=seed, total_steps=budget, num_threads=1)
    fpb = COMMON["frames_per_batch"]
    settings["eval_every"] = max(fpb, budget // EVALS_PER_RUN // fpb * fpb)
    if quick:
        settings["learning_starts"] = QUICK["learning_starts"]
        settings["eval_episodes"] = QUICK["eval_episodes"]
        settings["eval_every"] = budget  # one evaluation, at the end
    settings.update(ALL_STRATEGIES[strategy])
    settings.update(LOSSES[loss])
    return settings


def make_config(settings: Mapping[str, Any]):
    """A validated ``DQNConfig`` from :func:`job_settings` (clear error on unknown fields)."""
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


# ------------------------------------------------------------------ statistics
def normalise(env_id: str, score: float) -> float:
    """``(score - random) / (threshold - random)`` with the env's fixed values in :data:`ENVS`."""
    lo, hi = ENVS[env_id]["random"], ENVS[env_id]["threshold"]
    return (score - lo) / (hi - lo)
