"""A DQN training loop built from TorchRL parts, with COIN or a baseline strategy.

This is the loop behind the command line and the benchmarks. It is a plain
TorchRL pipeline: ``GymEnv`` + ``StepCounter`` + ``RewardSum``, an MLP
``QValueActor``, a ``Collector``, ``ReplayBuffer(LazyTensorStorage,
transform=RewardOffset)``, ``DQNLoss`` and a soft target update, with
:class:`~torchrl_coin.DualCOIN` watching the collected batches.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import (
    Compose,
    DTypeCastTransform,
    FlattenObservation,
    GymWrapper,
    MultiStepTransform,
    RenameTransform,
    RewardSum,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_coin.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_coin.coin.dual import DualCOIN
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.scale import SCALE_BASES
from torchrl_coin.coin.triggers import TRIGGER_NAMES, Trigger
from torchrl_coin.exploration.boltzmann import BoltzmannModule
from torchrl_coin.objectives.all_action import AllActionDQNLoss
from torchrl_coin.training._fast import (
    FastAllActionDQNLoss,
    FastDQNLoss,
    LeafwiseTensorStorage,
    lean_greedy_policy,
    skip_private_key_filter,
)
from torchrl_coin.training.denormals import flush_denormals
from torchrl_coin.training.gym_envs import (
    build_gym_env,
    is_minigrid,
    recorder_of,
    restore_reset_rng,
)
from torchrl_coin.transforms.optimistic_norm import OptimisticRewardNormalization
from torchrl_coin.transforms.reward_offset import TERMINAL_MODES, RewardOffset

__all__ = [
    "STRATEGIES",
    "DQNConfig",
    "PolyakUpdate",
    "RunResult",
    "config_dict",
    "env_horizon",
    "make_env",
    "make_q_network",
    "train_dqn",
]

#: strategies the loop knows: greedy dual-COIN, annealed epsilon-greedy, the
#: reward-shift baseline (a constant offset with annealed epsilon-greedy), annealed
#: Boltzmann, and "Optimistic (norm.)" (greedy, rewards normalised by the first
#: non-zero reward and shifted by ``gamma - 1``, Machado et al. 2015), and ``greedy``
#: (greedy acting on the raw reward: no offset, no exploration; the ablation that says
#: what COIN's offset adds to greedy acting and the loss).
STRATEGIES = ("dual-coin", "egreedy", "reward-shift", "boltzmann", "optimistic-norm", "greedy")
LOSSES = ("auto", "dqn", "all-action")


@dataclass
class DQNConfig:
    """Settings of one DQN run. Defaults follow the authors' reference code where it has one."""

    env_id: str = "CartPole-v1"
    """Gymnasium environment id."""
    strategy: str = "dual-coin"
    """One of ``STRATEGIES``."""
    total_steps: int = 50_000
    """Environment steps to train for."""
    seed: int = 0
    """Seed of torch, the env and the controller."""
    gamma: float = 0.99
    """Discount factor."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 32
    """Minibatch size."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the Q-network MLP."""
    buffer_size: int = 100_000
    """Replay buffer capacity."""
    learning_starts: int = 1_000
    """Environment steps before the first gradient step."""
    frames_per_batch: int = 1
    """Frames collected between two rounds of updates. ``1`` (default) acts with the
    freshest network, as the reference does; ``k > 1`` runs ``k * updates_per_frame``
    updates after every ``k`` frames (same update ratio, cheaper per frame, but the
    acting policy is up to ``k - 1`` updates stale)."""
    updates_per_frame: float = 1.0
    """Gradient steps per environment step."""
    tau: float = 0.005
    """Polyak rate of the target network (0.995 decay, as the reference)."""
    eps_init: float = 1.0
    """Epsilon-greedy start (egreedy and reward-shift)."""
    eps_end: float = 0.05
    """Epsilon-greedy end."""
    eps_fraction: float = 0.2
    """Fraction of ``total_steps`` over which epsilon anneals."""
    temperature_init: float = 1.0
    """Boltzmann start temperature (in Q-value units; untuned)."""
    temperature_end: float = 0.05
    """Boltzmann end temperature, reached after ``eps_fraction * total_steps`` (untuned)."""
    shift: float = 0.5
    """Reward-shift baseline's constant offset (Sun et al. 2022, as the reference)."""
    # --- dual-COIN ---
    terminal_correction: bool = True
    """Terminal-consistent offset (see the docs); ``False`` is the paper's plain ``r - B``.
    Read only when ``terminal`` is ``None``."""
    terminal: str | None = None
    """Terminal mode of the offset: ``"plain"``, ``"closed-form"`` or ``"absorbing"``
    (:class:`~torchrl_coin.RewardOffset`); ``None``: from ``terminal_correction``. Also
    used by the reward-shift baseline."""
    initial_fraction: float | None = None
    """DualCOIN: a start offset on the task's scale, ``B0 / (1 - gamma)`` this many value
    scales, set once learning begins (``None``: ``eps_b``)."""
    scale_basis: str = "reward"
    """DualCOIN: what the scaled start and bonus are measured from: ``"reward"``
    (``max |r| / (1 - gamma)``) or ``"return"`` (also bounded by ``max |G|``)."""
    bonus_fraction: float = 0.5
    """DualCOIN's ``bonus_rule="scaled"``: each iteration lowers the values by this many
    value scales."""
    trigger_options: dict[str, Any] = field(default_factory=dict)
    """Options of the named trigger (e.g. ``{"threshold": 0.1}`` for ``"converged"``)."""
    bonus_rule: str | float = "reference"
    """``"paper"``, ``"reference"`` (default, chosen in ``benchmarks/coin_defaults.py``) or a
    constant."""
    trigger: str | Trigger = "one-shot"
    """``"one-shot"`` (default, chosen in ``benchmarks/coin_defaults.py``), ``"dispersion"``
    or a Trigger object."""
    eps_b: float = 0.1
    dispersion_threshold: float = 0.05
    window: int = 10
    min_episodes_between: int = 10
    max_offset: float | None = None
    max_offset_ratio: float | None = None
    """DualCOIN guard: offset at most this multiple of ``max |r|`` (None: no guard)."""
    loss: str = "auto"
    """``"dqn"``: TorchRL's ``DQNLoss`` (taken action only); ``"all-action"``:
    :class:`~torchrl_coin.objectives.AllActionDQNLoss` (the untaken actions regressed to
    the target network too, as the authors' code does); ``"auto"`` (default):
    ``"all-action"`` for dual-COIN (chosen in ``benchmarks/coin_defaults.py``),
    ``"dqn"`` for every other strategy."""
    other_actions_weight: float = 0.3
    """Weight of the untaken actions' term of the all-action loss (``0`` gives
    ``DQNLoss``'s gradient, ``1`` the authors' loss); not read by ``loss="dqn"``. Default
    ``0.3``, chosen in ``benchmarks/coin_defaults.py`` (runs before 2026-12-14 used ``1``)."""
    double_dqn: bool = False
    """``DQNLoss(double_dqn=True)``: the online network picks the bootstrap action."""
    n_steps: int = 1
    """n-step returns through TorchRL's ``MultiStepTransform`` (``1``: one-step)."""
    prioritized: bool = False
    """Prioritized replay (proportional, alpha 0.6, beta 0.4, priorities from the loss's ``td_error``)
    with :class:`~torchrl_coin.replay.TorchPrioritizedSampler`."""
    eval_every: int = 0
    """Greedy evaluation every this many env steps (``0``: none)."""
    eval_episodes: int = 5
    """Episodes per greedy evaluation (separate env, seeded per evaluation)."""
    num_threads: int = 1
    """torch threads (1 is fastest for small MLPs and lets two runs share 2 cores)."""
    fast: bool = True
    """Fast paths with the same algorithm (see ``benchmarks/results/throughput``): the
    :class:`~torchrl_coin.training._fast.FastDQNLoss` shortcut of ``DQNLoss``, fused
    Adam, float subnormals flushed to zero during the run
    (:mod:`~torchrl_coin.training.denormals`), integer action encoding, a lean greedy
    acting module, only the keys the loss reads kept in the replay buffer, stored through
    :class:`~torchrl_coin.training._fast.LeafwiseTensorStorage`, the updates of one
    collected batch drawn in one ``rb.sample`` call, collector bookkeeping off.
    ``False`` runs the plain TorchRL pipeline (same targets, unfused Adam)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form tags written to the result (not read by the loop)."""

    def validate(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"DQNConfig: unknown loss {self.loss!r}; choose one of {LOSSES}.")
        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"DQNConfig: unknown strategy {self.strategy!r}; choose one of {STRATEGIES}."
            )
        for name in (
            "total_steps",
            "batch_size",
            "buffer_size",
            "frames_per_batch",
            "n_steps",
            "eval_episodes",
        ):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"DQNConfig: {name} must be an integer >= 1, got {v!r}.")
        if not (0.0 <= self.gamma < 1.0):
            raise ValueError(f"DQNConfig: gamma must be in [0, 1), got {self.gamma!r}.")
        if not (0.0 < self.tau <= 1.0):
            raise ValueError(f"DQNConfig: tau must be in (0, 1], got {self.tau!r}.")
        _check_number("other_actions_weight", self.other_actions_weight, low=0.0)
        if not isinstance(self.eval_every, int) or self.eval_every < 0:
            raise ValueError(
                f"DQNConfig: eval_every must be an integer >= 0, got {self.eval_every!r}."
            )
        for name in ("temperature_init", "temperature_end"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"DQNConfig: {name} must be a finite number > 0, got {v!r}.")
        if self.updates_per_frame < 0:
            raise ValueError(
                f"DQNConfig: updates_per_frame must be >= 0, got {self.updates_per_frame!r}."
            )
        _check_number("lr", self.lr, low=0.0, strict=True)
        for name in ("eps_init", "eps_end"):
            _check_number(name, getattr(self, name), low=0.0, high=1.0)
        _check_number("eps_fraction", self.eps_fraction, low=0.0, high=1.0, strict=True)
        _check_number("shift", self.shift)
        _check_number("eps_b", self.eps_b, low=0.0)
        _check_number("dispersion_threshold", self.dispersion_threshold, low=0.0)
        for name in ("max_offset", "max_offset_ratio"):
            if getattr(self, name) is not None:
                _check_number(name, getattr(self, name), low=0.0)
        for name, low in (("window", 2), ("min_episodes_between", 0), ("learning_starts", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"DQNConfig: {name} must be an integer >= {low}, got {v!r}.")
        if not isinstance(self.bonus_rule, (int, float)) or isinstance(self.bonus_rule, bool):
            if self.bonus_rule not in ("paper", "reference", "vanilla", "scaled"):
                raise ValueError(
                    f"DQNConfig: unknown bonus_rule {self.bonus_rule!r}; use 'paper', "
                    "'reference', 'vanilla', 'scaled' or a number >= 0 (a constant bonus)."
                )
        else:
            _check_number("bonus_rule", self.bonus_rule, low=0.0)
        if not isinstance(self.trigger, Trigger) and self.trigger not in TRIGGER_NAMES:
            raise ValueError(
                f"DQNConfig: unknown trigger {self.trigger!r}; use one of {TRIGGER_NAMES} "
                "or a Trigger object (torchrl_coin.coin.triggers)."
            )
        if self.terminal is not None and self.terminal not in TERMINAL_MODES:
            raise ValueError(
                f"DQNConfig: unknown terminal {self.terminal!r}; use one of {TERMINAL_MODES} "
                "or None (from terminal_correction)."
            )
        if self.initial_fraction is not None:
            _check_number("initial_fraction", self.initial_fraction, low=0.0)
        _check_number("bonus_fraction", self.bonus_fraction, low=0.0)
        if self.scale_basis not in SCALE_BASES:
            raise ValueError(
                f"DQNConfig: unknown scale_basis {self.scale_basis!r}; use one of {SCALE_BASES}."
            )
        if not isinstance(self.trigger_options, dict):
            raise ValueError(
                f"DQNConfig: trigger_options must be a dict, got {self.trigger_options!r}."
            )


def terminal_mode(config: DQNConfig) -> str:
    """The offset's terminal mode: ``config.terminal``, else from ``terminal_correction``."""
    if config.terminal is not None:
        return config.terminal
    return "closed-form" if config.terminal_correction else "plain"


def _trigger_options(config: DQNConfig) -> dict[str, Any]:
    """The named trigger's options: the dispersion settings go to the dispersion triggers."""
    if isinstance(config.trigger, Trigger):
        return {}
    options = dict(config.trigger_options)
    if config.trigger in ("dispersion", "one-shot"):
        options.setdefault("threshold", config.dispersion_threshold)
        options.setdefault("window", config.window)
        options.setdefault("min_episodes_between", config.min_episodes_between)
    return options


def _check_number(
    name: str,
    value: Any,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    strict: bool = False,
) -> None:
    """A finite real number in ``[low, high]`` (``(low, high]`` with ``strict``), else a clear error."""
    ok = (
        isinstance(value, (int, float))
        and not isinstance(value, bool)
        and math.isfinite(value)
        and (value > low if strict else value >= low)
        and value <= high
    )
    if not ok:
        where = f"in ({low}, {high}]" if strict else f"in [{low}, {high}]"
        raise ValueError(f"DQNConfig: {name} must be a finite number {where}, got {value!r}.")


@dataclass
class RunResult:
    """What a run produced: episode returns with the env step at which each ended.

    Examples:
        >>> from torchrl_coin.training import DQNConfig, train_dqn
        >>> res = train_dqn(DQNConfig(total_steps=200, learning_starts=100, hidden=(8,)))
        >>> res.episode_steps[0] > 0, len(res.episode_returns) == len(res.episode_steps)
        (True, True)
        >>> res.last_mean(3) == sum(res.episode_returns[-3:]) / 3
        True
    """

    config: DQNConfig
    episode_steps: list[int]
    episode_returns: list[float]
    coin_history: list[tuple[int, float, float]]
    final_offset: float
    iterations: int
    wall_time: float
    eval_steps: list[int] = field(default_factory=list)
    """Env steps at which the greedy evaluations ran."""
    eval_returns: list[float] = field(default_factory=list)
    """Mean undiscounted return of each greedy evaluation."""
    resumed_at: int | None = None
    """Env step of the checkpoint this run resumed from (``None``: started fresh)."""
    resumed_exact: bool = True
    """``False`` if it resumed from a mid-episode checkpoint (see :func:`train_dqn`)."""
    eval_time: float = 0.0
    """Seconds of ``wall_time`` spent in greedy evaluations."""

    @property
    def steps_per_second(self) -> float:
        """Training env steps per second of this process (greedy evaluations not counted;
        a resumed run counts the steps after its checkpoint)."""
        steps = self.config.total_steps - (self.resumed_at or 0)
        return steps / max(self.wall_time - self.eval_time, 1e-9)

    def last_mean(self, n: int = 10) -> float:
        """Mean return of the last ``n`` episodes (``nan`` if none ended)."""
        tail = self.episode_returns[-n:]
        return sum(tail) / len(tail) if tail else float("nan")


class PolyakUpdate(TargetNetUpdater):
    """Soft target update ``target <- (1 - tau) * target + tau * source`` in one fused call.

    Same update as TorchRL's ``SoftUpdate(loss, tau=tau)``, done with
    ``torch._foreach_lerp_`` over all parameters at once instead of a loop over
    tensordict leaves (measured: 0.28 ms -> 0.015 ms per update for a 2x256 MLP on
    2 CPU cores, see benchmarks/).
    """

    def __init__(self, loss_module: DQNLoss, *, tau: float) -> None:
        if not (0.0 < tau <= 1.0):
            raise ValueError(f"PolyakUpdate: tau must be in (0, 1], got {tau!r}.")
        super().__init__(loss_module)
        self.tau = float(tau)
        self._pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def _step(self, p_source: torch.Tensor, p_target: torch.Tensor) -> None:  # pragma: no cover
        p_target.data.lerp_(p_source.data, self.tau)

    def _collect_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        if not self.initialized:
            self.init_()
        src, dst = [], []
        for key in self._sources.keys(True, True):
            key = (key,) if isinstance(key, str) else key
            src.append(self._sources.get(key).data)
            dst.append(self._targets.get(("target_" + key[0], *key[1:])).data)
        return src, dst

    def step(self) -> None:
        if self._pairs is None:
            self._pairs = self._collect_pairs()
        src, dst = self._pairs
        torch._foreach_lerp_(dst, src, self.tau)


def env_horizon(env_id: str) -> int | None:
    """The episode time limit of ``env_id`` (``None`` if it has none).

    Gymnasium's registered ``max_episode_steps``; MiniGrid envs register none and
    truncate at their own ``max_steps``, which is read from the env.
    """
    import gymnasium as gym

    if is_minigrid(env_id):
        env = build_gym_env(env_id)
        try:
            return int(env.unwrapped.max_steps)
        finally:
            env.close()
    try:
        return gym.spec(env_id).max_episode_steps
    except gym.error.Error:
        return None


def make_env(
    env_id: str, seed: int = 0, *, step_counter: bool = True, **gym_kwargs: Any
) -> TransformedEnv:
    """A TorchRL ``GymWrapper`` of ``env_id`` with ``StepCounter`` and ``RewardSum``.

    Time limits are truncation, never termination. MiniGrid envs observe the 7x7x3
    agent view, flattened to 147 floats (``FlattenObservation`` + ``DTypeCastTransform``),
    as the authors' code does. ``step_counter=False`` leaves out the ``StepCounter``
    (the loop reads no ``step_count``; the env's own time limit still truncates).
    ``gym_kwargs`` go to ``GymWrapper`` (e.g. ``categorical_action_encoding``). The
    gymnasium env is wrapped in :class:`~torchrl_coin.training.gym_envs.ResetRNGRecorder`
    (what resuming from a checkpoint needs).

    Examples:
        >>> from torchrl_coin.training import make_env
        >>> env = make_env("CartPole-v1", seed=0)
        >>> td = env.rollout(5)
        >>> td["observation"].shape, td["next", "episode_reward"][-1].item()
        (torch.Size([5, 4]), 5.0)
    """
    try:
        base = GymWrapper(build_gym_env(env_id), **gym_kwargs)
    except ValueError:
        raise
    except Exception as err:  # gymnasium raises several error types for unknown ids
        raise ValueError(
            f"make_env: cannot create {env_id!r} ({type(err).__name__}: {err}). Check the id; "
            "LunarLander needs `pip install box2d`, MiniGrid envs `pip install minigrid`."
        ) from err
    parts: list = []
    if is_minigrid(env_id):
        parts += [  # TorchRL names a uint8 image observation "pixels"
            RenameTransform(["pixels"], ["observation"]),
            FlattenObservation(-3, -1, in_keys=["observation"]),
            DTypeCastTransform(torch.uint8, torch.float32, in_keys=["observation"]),
        ]
    if step_counter:
        parts.append(StepCounter())
    parts.append(RewardSum())
    env = TransformedEnv(base, Compose(*parts))
    env.set_seed(seed)
    return env


def make_q_network(env: TransformedEnv, hidden: tuple[int, ...] = (256, 256)) -> QValueActor:
    """An MLP ``QValueActor`` for the env's observation and discrete action spec."""
    action_spec = env.action_spec
    num_actions = action_spec.space.n
    mlp = MLP(out_features=num_actions, num_cells=list(hidden), activation_class=torch.nn.ReLU)
    actor = QValueActor(mlp, in_keys=["observation"], spec=action_spec)
    with torch.no_grad():
        actor(env.fake_tensordict())
    return actor


def train_dqn(
    config: DQNConfig,
    *,
    progress: bool = False,
    on_episode: Callable[[int, float], None] | None = None,
    on_start: Callable[[dict[str, Any]], None] | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    checkpoint_every: int = 10_000,
    resume: bool = False,
) -> RunResult:
    """Trains one DQN agent; returns the episode returns and COIN's history.

    Args:
        config: the run's settings.
        progress: show a tqdm progress bar.
        on_episode: called as ``on_episode(env_step, episode_return)`` when an episode ends.
        on_start: called once before the first collected batch (after a resume has
            restored the state) with the run's parts: ``{"coin": DualCOIN | None,
            "offset": RewardOffset | None, "loss": ..., "replay_buffer": ...,
            "policy": ..., "frames": int}``; for monitoring (read, don't replace them).
        checkpoint_path: where to write checkpoints (atomically; ``None``: none).
        checkpoint_every: env steps between checkpoints. A checkpoint is written at the
            first episode end (the last frame of a collected batch) after each
            ``checkpoint_every`` steps, and at the end of the run; episode ends are
            where the env's state is known (the collector has just reset it). If no
            episode ends on a batch boundary before the next multiple of
            ``checkpoint_every`` (a solved CartPole with 500-step episodes and
            ``frames_per_batch=4`` can stay out of phase for ever), a *mid-episode*
            checkpoint is written there instead.
        resume: continue from ``checkpoint_path`` (which must exist and hold a run of
            the same config). From an episode-end checkpoint on CPU the resumed run
            repeats the uninterrupted run exactly: same episodes, same COIN iterations
            (tested with SIGKILL). From a mid-episode checkpoint it is not exact: the
            interrupted episode is dropped (its partial return is never recorded; with
            n-step returns its last ``n - 1`` pending transitions are not stored) and a
            new episode starts from the env's generator as it was; a ``UserWarning``
            says so and ``RunResult.resumed_exact`` is ``False``.

    Examples:
        >>> from torchrl_coin.training import DQNConfig, train_dqn
        >>> cfg = DQNConfig(total_steps=300, learning_starts=100, hidden=(16,), seed=0)
        >>> res = train_dqn(cfg)
        >>> len(res.episode_returns) > 0, res.iterations >= 0
        (True, True)
    """
    config.validate()
    # fast path: flush float subnormals for the run (Adam's decaying moments otherwise
    # slow its step down 3-4x; see torchrl_coin.training.denormals); the plain path
    # leaves the thread's mode as the caller set it
    with flush_denormals() if config.fast else contextlib.nullcontext():
        return _train(
            config,
            progress=progress,
            on_episode=on_episode,
            on_start=on_start,
            checkpoint_path=checkpoint_path,
            checkpoint_every=checkpoint_every,
            resume=resume,
        )


def _train(
    config: DQNConfig,
    *,
    progress: bool,
    on_episode: Callable[[int, float], None] | None,
    on_start: Callable[[dict[str, Any]], None] | None,
    checkpoint_path: str | os.PathLike | None,
    checkpoint_every: int,
    resume: bool,
) -> RunResult:
    """The body of :func:`train_dqn` (its arguments, the config validated)."""
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise ValueError(
            f"train_dqn: checkpoint_every must be an integer >= 1, got {checkpoint_every!r}."
        )
    if resume and checkpoint_path is None:
        raise ValueError("train_dqn: resume=True needs checkpoint_path.")
    saved = _load_resume_state(checkpoint_path, config) if resume else None
    if config.fast:
        _import_pandas_once()
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    env = make_env(config.env_id, config.seed, **_env_kwargs(config.fast))
    horizon = env_horizon(config.env_id)
    qnet = make_q_network(env, config.hidden)

    # what acts in the collector: the Q-network's greedy action (a lean module on the fast path)
    use_coin = config.strategy == "dual-coin"
    needs_values = config.strategy == "boltzmann"  # Boltzmann reads the action values
    actor = (None if needs_values or not config.fast else lean_greedy_policy(qnet)) or qnet
    offset = None
    if config.strategy == "reward-shift":
        # gamma always: n-step rewards need it too
        offset = RewardOffset(
            config.shift,
            terminal=config.terminal or "plain",
            gamma=config.gamma,
            absorbing_tau=config.tau,
        )
    elif use_coin:
        offset = RewardOffset(
            0.0, terminal=terminal_mode(config), gamma=config.gamma, absorbing_tau=config.tau
        )
    norm = (
        OptimisticRewardNormalization(config.gamma)
        if config.strategy == "optimistic-norm"
        else None
    )
    anneal = max(1, int(config.eps_fraction * config.total_steps))
    if config.strategy in ("egreedy", "reward-shift"):
        explore = EGreedyModule(
            env.action_spec,
            eps_init=config.eps_init,
            eps_end=config.eps_end,
            annealing_num_steps=anneal,
        )
    elif config.strategy == "boltzmann":
        explore = BoltzmannModule(
            env.action_spec,
            temperature_init=config.temperature_init,
            temperature_end=config.temperature_end,
            annealing_num_steps=anneal,
        )
    else:
        explore = None
    policy = actor if explore is None else TensorDictSequential(actor, explore)

    rb_transforms = []
    if config.n_steps > 1:
        rb_transforms.append(MultiStepTransform(n_steps=config.n_steps, gamma=config.gamma))
    rb_transforms += [t for t in (offset, norm) if t is not None]
    storage_cls = LeafwiseTensorStorage if config.fast else LazyTensorStorage
    rb_cls = TensorDictReplayBuffer if config.prioritized else ReplayBuffer
    rb = rb_cls(
        storage=storage_cls(config.buffer_size),
        sampler=_prioritized_sampler(config) if config.prioritized else None,
        # fast path: the batch size is given to each sample() (one call may draw several)
        batch_size=None if config.fast else config.batch_size,
        transform=Compose(*rb_transforms)
        if len(rb_transforms) > 1
        else (rb_transforms or [None])[0],
    )
    if resolved_loss(config) == "all-action":
        loss_cls = FastAllActionDQNLoss if config.fast else AllActionDQNLoss
        loss_kwargs = {"other_actions_weight": config.other_actions_weight}
    else:
        loss_cls = FastDQNLoss if config.fast else DQNLoss
        loss_kwargs = {}
    loss = loss_cls(
        qnet,
        action_space=env.action_spec,
        delay_value=True,
        double_dqn=config.double_dqn,
        **loss_kwargs,
    )
    loss.make_value_estimator(gamma=config.gamma)
    updater = PolyakUpdate(loss, tau=config.tau)
    optim = torch.optim.Adam(loss.parameters(), lr=config.lr, **_adam_kwargs(config.fast))
    # fast path: the optimizer's parameters, whose gradients each update clears
    # (Optimizer.zero_grad's wrappers: ~10 us an update, benchmarks/update_pieces.py)
    grads_of = [p for g in optim.param_groups for p in g["params"]] if config.fast else None
    # what the replay buffer stores: the keys the loss and the offset read (fast path)
    stored_keys = _stored_keys(loss, offset, n_step=config.n_steps > 1) if config.fast else None

    coin = None
    if use_coin:
        coin = DualCOIN(
            offset,
            qnet,
            rb,
            gamma=config.gamma,
            horizon=horizon,
            eps_b=config.eps_b,
            bonus_rule=config.bonus_rule,
            bonus_fraction=config.bonus_fraction,
            initial_fraction=config.initial_fraction,
            scale_basis=config.scale_basis,
            trigger=config.trigger,
            trigger_options=_trigger_options(config),
            loss_module=loss,
            guard=OffsetGuard(
                max_offset=config.max_offset, max_offset_ratio=config.max_offset_ratio
            ),
            seed=config.seed,
        )
    evaluator = _GreedyEvaluator(config, qnet) if config.eval_every > 0 else None
    parts = _Parts(loss, optim, rb, coin, explore, offset, norm, stored_keys)

    episode_steps: list[int] = []
    episode_returns: list[float] = []
    eval_steps: list[int] = []
    eval_returns: list[float] = []
    frames = 0
    update_debt = 0.0
    if saved is not None:
        parts.load_state_dict(saved["parts"])
        frames = int(saved["frames"])
        update_debt = float(saved["update_debt"])
        episode_steps = [int(x) for x in saved["episode_steps"]]
        episode_returns = [float(x) for x in saved["episode_returns"]]
        eval_steps = [int(x) for x in saved["eval_steps"]]
        eval_returns = [float(x) for x in saved["eval_returns"]]
        # the env's generator as it was before the reset that began the current episode:
        # the collector's first reset below starts that same episode again
        recorder = recorder_of(env)
        if recorder is not None and saved["env_rng"] is not None:
            restore_reset_rng(recorder, saved["env_rng"])
        if not saved["episode_boundary"] and frames < config.total_steps:
            # mid-episode: the collector starts a new episode; the n-step window of the
            # interrupted one must not be joined to it
            for t in _rb_transforms(rb):
                if isinstance(t, MultiStepTransform):
                    t._buffer = None
            warnings.warn(
                f"train_dqn: resuming from a mid-episode checkpoint (env step {frames}): the "
                "interrupted episode is dropped and a new one starts, so the run from here "
                "is not identical to an uninterrupted one.",
                UserWarning,
                stacklevel=2,
            )
    saved_finished = frames >= config.total_steps
    remaining = config.total_steps - frames
    collector = None
    if remaining > 0:
        collector = Collector(
            env,
            policy,
            frames_per_batch=config.frames_per_batch,
            total_frames=remaining,
            auto_register_policy_transforms=False,
            exploration_type=ExplorationType.RANDOM,
            **(_FAST_COLLECTOR_KWARGS if config.fast else {}),
        )
        if config.fast:
            skip_private_key_filter(collector, env)
    if saved is not None:
        torch.set_rng_state(saved["torch_rng"])  # after everything that draws at construction
    if on_start is not None:
        on_start(
            {
                "coin": coin,
                "offset": offset,
                "loss": loss,
                "replay_buffer": rb,
                "policy": policy,
                "frames": frames,
            }
        )
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=config.total_steps, initial=frames, desc=f"{config.env_id} {config.strategy}"
        )

    def save(last_done: bool) -> None:
        recorder = recorder_of(env)
        env_rng = None
        if recorder is not None:
            # at an episode end: the state before the reset the collector just did (the
            # resumed collector redoes it); mid-episode: the generator as it is now
            env_rng = recorder.state_before_reset if last_done else recorder.current_state()
        state = {
            "config": config_dict(config),
            "frames": frames,
            "update_debt": update_debt,
            "episode_steps": list(episode_steps),
            "episode_returns": list(episode_returns),
            "eval_steps": list(eval_steps),
            "eval_returns": list(eval_returns),
            "parts": parts.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "env_rng": env_rng,
            "episode_boundary": bool(last_done),
        }
        save_checkpoint(checkpoint_path, state)

    next_checkpoint = (frames // checkpoint_every + 1) * checkpoint_every
    next_eval = (frames // config.eval_every + 1) * config.eval_every if evaluator else None
    eval_time = 0.0
    start = time.perf_counter()
    for batch in collector if collector is not None else ():
        batch = batch.reshape(-1)
        n = batch.numel()
        if coin is not None:
            coin.observe(batch)
        if norm is not None:
            norm.observe(batch)
        done = batch.get(("next", "done")).reshape(-1)
        if done.any():
            rets = batch.get(("next", "episode_reward")).reshape(-1)
            for i in done.nonzero().reshape(-1).tolist():
                episode_steps.append(frames + i + 1)
                episode_returns.append(float(rets[i]))
                if on_episode is not None:
                    on_episode(frames + i + 1, float(rets[i]))
        rb.extend(batch if stored_keys is None else batch.select(*stored_keys, strict=False))
        frames += n
        if frames >= config.learning_starts:
            update_debt += config.updates_per_frame * n
            num_updates = int(update_debt)
            update_debt -= num_updates
            for sample in _minibatches(
                rb, num_updates, config.batch_size, config.fast, split=not config.prioritized
            ):
                loss_td = loss(sample)
                if grads_of is None:
                    optim.zero_grad(set_to_none=True)
                else:  # what zero_grad(set_to_none=True) does, without its wrappers
                    for p in grads_of:
                        p.grad = None
                loss_td["loss"].backward()
                optim.step()
                updater.step()
                if config.prioritized:
                    rb.update_tensordict_priority(sample)
                if coin is not None:
                    coin.observe_loss(sample)
        if coin is not None:
            coin.step()
        if explore is not None:
            explore.step(n)
        if evaluator is not None and frames >= next_eval:
            t_eval = time.perf_counter()
            eval_steps.append(frames)
            eval_returns.append(evaluator.evaluate(len(eval_steps)))
            eval_time += time.perf_counter() - t_eval
            next_eval = (frames // config.eval_every + 1) * config.eval_every
        if checkpoint_path is not None and frames >= next_checkpoint:
            last_done = bool(done[-1])
            # no aligned episode end for a whole interval: a mid-episode checkpoint
            if last_done or frames >= next_checkpoint + checkpoint_every:
                save(last_done)
                next_checkpoint = (frames // checkpoint_every + 1) * checkpoint_every
        if bar is not None:
            bar.update(n)
            if episode_returns:
                post = {"return": f"{sum(episode_returns[-10:]) / len(episode_returns[-10:]):.1f}"}
                if coin is not None:
                    post["B"] = f"{coin.offset:.2f}"
                bar.set_postfix(post, refresh=False)
    wall = time.perf_counter() - start
    if collector is not None:
        collector.shutdown()
        if checkpoint_path is not None:
            save(False)  # the finished run (resuming it trains nothing more)
    if evaluator is not None:
        evaluator.close()
    if bar is not None:
        bar.close()
    return RunResult(
        config=config,
        episode_steps=episode_steps,
        episode_returns=episode_returns,
        coin_history=list(coin.history) if coin is not None else [],
        final_offset=float(offset.offset) if offset is not None else 0.0,
        iterations=coin.iterations if coin is not None else 0,
        wall_time=wall,
        eval_steps=eval_steps,
        eval_returns=eval_returns,
        resumed_at=int(saved["frames"]) if saved is not None else None,
        resumed_exact=saved is None or bool(saved["episode_boundary"]) or saved_finished,
        eval_time=eval_time,
    )


class _Parts:
    """The stateful pieces of a run, saved and restored together."""

    def __init__(self, loss, optim, rb, coin, explore, offset, norm, stored_keys=None) -> None:
        self.loss, self.optim, self.rb = loss, optim, rb
        self.coin, self.explore, self.offset, self.norm = coin, explore, offset, norm
        self.stored_keys = stored_keys

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "loss": self.loss.state_dict(),
            "optim": self.optim.state_dict(),
            "replay_buffer": _replay_state(self.rb),
        }
        for name in ("coin", "explore", "offset", "norm"):
            part = getattr(self, name)
            if part is not None:
                out[name] = part.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        _load_replay_state(self.rb, state["replay_buffer"], self.stored_keys)
        for name in ("offset", "norm", "explore", "coin"):
            part = getattr(self, name)
            if part is not None:
                if name not in state:
                    raise CheckpointError(f"checkpoint has no state for {name!r}.")
                part.load_state_dict(state[name])


def _replay_state(rb: ReplayBuffer) -> dict[str, Any]:
    """The filled part of the buffer's storage, its write cursor and the sampler's state."""
    storage = rb.storage
    n = len(storage)
    data = storage[torch.arange(n)] if n else None
    state: dict[str, Any] = {
        "len": n,
        "data": data.to_dict() if data is not None else None,
        "cursor": int(getattr(rb._writer, "_cursor", 0)),
        "sampler": rb._sampler.state_dict(),
    }
    # TorchRL's n-step transform keeps the last n-1 steps between two extend calls
    for i, t in enumerate(_rb_transforms(rb)):
        if isinstance(t, MultiStepTransform) and getattr(t, "_buffer", None) is not None:
            state[f"multistep_{i}"] = t._buffer.to_dict()
    return state


def _load_replay_state(
    rb: ReplayBuffer, state: dict[str, Any], stored_keys: list | None = None
) -> None:
    """Restores :func:`_replay_state`. ``stored_keys``: what this run keeps of each frame
    (a checkpoint written when an n-step run still stored every key is reduced to it)."""
    from tensordict import TensorDict

    n = int(state["len"])
    if n:
        data = TensorDict.from_dict(state["data"], batch_size=[n])
        if stored_keys is not None:
            data = data.select(*stored_keys, *_MULTISTEP_OUT_KEYS, strict=False)
        rb.storage.set(torch.arange(n), data)
    rb._writer._cursor = int(state["cursor"])
    rb._sampler.load_state_dict(state["sampler"])
    for i, t in enumerate(_rb_transforms(rb)):
        key = f"multistep_{i}"
        if key in state:
            buf = state[key]
            t._buffer = TensorDict.from_dict(buf, batch_size=[next(iter(_leaves(buf))).shape[0]])
            if stored_keys is not None:
                t._buffer = t._buffer.select(*stored_keys, strict=False)


def _leaves(d: dict) -> Any:
    for v in d.values():
        if isinstance(v, dict):
            yield from _leaves(v)
        else:
            yield v


def _rb_transforms(rb: ReplayBuffer) -> list:
    t = rb._transform
    if t is None:
        return []
    if isinstance(t, Compose):
        return list(t.transforms)
    return [t]


def _load_resume_state(path: str | os.PathLike, config: DQNConfig) -> dict[str, Any]:
    """Reads a checkpoint and checks that it belongs to a run of ``config``."""
    state = load_checkpoint(path)
    mine, theirs = config_dict(config), state.get("config", {})
    # a setting added after the checkpoint was written: the run had its behaviour then
    theirs = {**{k: v for k, v in _ADDED_SETTINGS.items() if k not in theirs}, **theirs}
    diff = sorted(
        k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k) and k != "extra"
    )
    if diff:
        shown = ", ".join(
            f"{k}: {theirs.get(k)!r} in the checkpoint, {mine.get(k)!r} now" for k in diff[:4]
        )
        raise CheckpointError(
            f"checkpoint {str(path)!r} was written by a run with other settings ({shown}); "
            "resume with the same settings, or start a new run without --resume."
        )
    return state


def resolved_loss(config: DQNConfig) -> str:
    """The loss a config trains with: ``"dqn"`` or ``"all-action"`` (``"auto"`` resolved)."""
    if config.loss == "auto":
        return "all-action" if config.strategy == "dual-coin" else "dqn"
    return config.loss


# DQNConfig fields added after checkpoints were first written, with the behaviour that
# runs without the field had (what a checkpoint lacking the field was trained with)
_ADDED_SETTINGS: dict[str, Any] = {"loss": "dqn", "other_actions_weight": 1.0}


def _prioritized_sampler(config: DQNConfig):
    from torchrl_coin.replay import TorchPrioritizedSampler

    return TorchPrioritizedSampler(config.buffer_size, alpha=0.6, beta=0.4)


class _GreedyEvaluator:
    """Greedy episodes on a separate env; evaluation ``i`` seeds it with ``seed + 10_000 + i``."""

    def __init__(self, config: DQNConfig, qnet: QValueActor) -> None:
        self.config = config
        self.env = make_env(config.env_id, config.seed + 10_000, **_env_kwargs(config.fast))
        self.policy = (lean_greedy_policy(qnet) if config.fast else None) or qnet
        limit = env_horizon(config.env_id)
        self.max_steps = limit if limit is not None else 10_000

    @torch.no_grad()
    def evaluate(self, index: int) -> float:
        self.env.set_seed(self.config.seed + 10_000 + index)
        total = 0.0
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(self.config.eval_episodes):
                td = self.env.rollout(self.max_steps, self.policy, break_when_any_done=True)
                total += float(td.get(("next", "reward")).sum())
        return total / self.config.eval_episodes

    def close(self) -> None:
        self.env.close()


def config_dict(config: DQNConfig) -> dict[str, Any]:
    """A JSON-friendly dict of a config (triggers are written by class name; the loss as
    resolved: ``"auto"`` is written as the loss it stands for)."""
    out = dataclasses.asdict(config)
    out["loss"] = resolved_loss(config)
    if isinstance(config.trigger, Trigger):
        out["trigger"] = type(config.trigger).__name__
    out["hidden"] = list(config.hidden)
    return {
        k: (v if not (isinstance(v, float) and math.isnan(v)) else None) for k, v in out.items()
    }


# ------------------------------------------------------------------ fast-path helpers
#: collector options of the fast path: the loop consumes each batch (``coin.observe``,
#: ``rb.extend``) before the next one, so the collector may hand out its own buffer
#: (``return_same_td``) and skip the trajectory ids nobody reads.
_FAST_COLLECTOR_KWARGS: dict[str, Any] = {
    "return_same_td": True,
    "track_traj_ids": False,
    "trust_policy": True,
}


def _env_kwargs(fast: bool) -> dict[str, Any]:
    """Fast path: integer actions (same env) and no ``StepCounter`` (nobody reads it)."""
    return {"categorical_action_encoding": True, "step_counter": False} if fast else {}


def _adam_kwargs(fast: bool) -> dict[str, Any]:
    """``fused=True`` on the fast path (one kernel for all parameters: 0.76 -> 0.15 ms)."""
    return {"fused": True} if fast else {}


#: what TorchRL's ``MultiStepTransform`` adds to each stored n-step transition
_MULTISTEP_OUT_KEYS = ("steps_to_next_obs", "gamma", "nonterminal", ("next", "original_reward"))


def _stored_keys(loss: DQNLoss, offset: RewardOffset | None, *, n_step: bool = False) -> list:
    """The keys of a collected frame the replay buffer must keep: what ``DQNLoss`` reads,
    plus the offset's keys (with ``n_step``: plus the done flags ``MultiStepTransform``
    reads; keys it creates itself are skipped by ``select(strict=False)``).

    The collector also writes ``step_count``, ``episode_reward``, ``truncated`` and
    the collector's own keys; nobody reads them from the buffer, and each extra key
    costs time in every ``extend`` and ``sample`` (and, with n-step returns, in the
    transform's concatenation and gather of every collected batch).
    """
    keys = {_unravel(k) for k in loss.in_keys}
    keys.add(("next", "terminated"))
    if n_step:  # MultiStepTransform's done_key and done_keys
        keys |= {("next", "done"), ("next", "truncated")}
    for k in offset.in_keys if offset is not None else ():
        keys.add(offset._transition_key(k))
    return sorted(keys, key=str)


def _unravel(key: Any) -> Any:
    return key if isinstance(key, str) else tuple(key) if len(key) > 1 else key[0]


def _minibatches(
    rb: ReplayBuffer, num_updates: int, batch_size: int, fast: bool, *, split: bool = True
):
    """``num_updates`` minibatches of ``batch_size``.

    Fast path: one ``rb.sample(num_updates * batch_size)`` split in ``num_updates``
    parts. The sampler draws uniformly with replacement and the buffer and the
    offset do not change during one round of updates, so this is the same
    distribution as ``num_updates`` separate calls, with one call's overhead.
    """
    if num_updates <= 0:
        return
    if not fast:
        for _ in range(num_updates):
            yield rb.sample()
        return
    if num_updates == 1 or not split:  # prioritized: priorities change between updates
        for _ in range(num_updates):
            yield rb.sample(batch_size)
        return
    yield from rb.sample(num_updates * batch_size).split(batch_size)


_PANDAS_TRIED = False


def _import_pandas_once() -> None:
    """Imports pandas if installed: ``TensorDict.from_any`` (run on every output of a
    ``TensorDictModule``) calls ``importlib.util.find_spec("pandas")``, which is
    much cheaper once the module is in ``sys.modules``."""
    global _PANDAS_TRIED
    if not _PANDAS_TRIED:
        _PANDAS_TRIED = True
        with contextlib.suppress(ImportError):
            import pandas  # noqa: F401
