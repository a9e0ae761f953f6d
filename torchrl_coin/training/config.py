"""The settings of one DQN run: :class:`DQNConfig`, its checks, and its JSON form."""

from __future__ import annotations

import dataclasses
import inspect
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from torchrl_coin.coin.scale import SCALE_BASES, START_BASES
from torchrl_coin.coin.trigger_names import TRIGGER_NAMES
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.training._device import resolve_device
from torchrl_coin.training._settings_history import REMOVED_SETTINGS, removed_setting_error
from torchrl_coin.training.strategies import STRATEGIES, get_strategy, strategy_names
from torchrl_coin.transforms.reward_offset import ABSORBING_CLOCKS, CAP_STATISTICS, TERMINAL_MODES

__all__ = [
    "COMPILE_MODES",
    "LOSSES",
    "STRATEGIES",
    "DQNConfig",
    "config_dict",
    "resolve_device",
    "resolved_loss",
]

#: the losses a run can train with (``"auto"``: the strategy's default)
LOSSES = ("auto", "dqn", "all-action")
#: ``torch.compile``'s modes
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")


@dataclass
class DQNConfig:
    """Settings of one DQN run. Defaults follow the authors' reference code where it has one."""

    env_id: str = "CartPole-v1"
    """Gymnasium environment id."""
    strategy: str = field(default="dual-coin-egreedy", metadata={"choices": strategy_names})
    """How the agent explores: one of ``STRATEGIES`` (see :mod:`~torchrl_coin.training.strategies`)."""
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
    terminal: str | None = field(default=None, metadata={"choices": TERMINAL_MODES})
    """Terminal mode of the offset: ``"plain"`` (the paper's ``r - B``), ``"closed-form"``
    (the terminal-consistent offset), ``"absorbing"`` or ``"capped"``
    (:class:`~torchrl_coin.RewardOffset`); ``None``: dual-COIN's default, ``"capped"``.
    Also used by the reward-shift baseline (``None``: plain)."""
    terminal_cap: str = field(default="median", metadata={"choices": CAP_STATISTICS})
    """The capped terminal value's per-step reward ``c``: the median of the first 10,000
    non-terminal rewards (default) or the largest seen (:class:`~torchrl_coin.RewardOffset`'s
    ``cap``). Read only when the terminal mode is ``"capped"``."""
    terminal_ending_floor: bool = True
    """The capped terminal value's charge at least the largest terminal reward seen, at most
    the closed form (default; :class:`~torchrl_coin.RewardOffset`'s ``ending_floor``). Read
    only when the terminal mode is ``"capped"``."""
    terminal_iteration_charge: bool = False
    """The capped terminal value charges every raise of the offset past its start as the
    closed form does, so that each COIN iteration lowers every value by ``b / (1 - gamma)``
    (:class:`~torchrl_coin.RewardOffset`'s ``iteration_charge``). Read only when the terminal
    mode is ``"capped"``."""
    absorbing_clock: str = field(default="updates", metadata={"choices": ABSORBING_CLOCKS})
    """``terminal="absorbing"``: what advances the learned terminal value, every learner
    update or every sampled terminal transition (:class:`~torchrl_coin.RewardOffset`)."""
    initial_fraction: float | None = 1.0
    """DualCOIN: a start offset on the task's scale, ``B0 / (1 - gamma)`` this many value
    scales, set once learning begins and a reward has been seen (default ``1.0``: with the
    default ``start_basis="median"``, ``B0`` = the median per-step reward; ``None``: the
    offset stays at ``eps_b``)."""
    scale_basis: str = field(default="return", metadata={"choices": SCALE_BASES})
    """DualCOIN: what the scaled start and bonus are measured from: ``"reward"``
    (``max |r| / (1 - gamma)``) or ``"return"`` (also bounded by ``max |G|``)."""
    start_basis: str | None = field(default="median", metadata={"choices": START_BASES})
    """DualCOIN: ``"nonterminal"`` sizes the scaled start by the largest non-terminal reward
    (``B0 = initial_fraction * max r``), ``"bound"`` by the return bound
    ``max(0, r_nt) / (1 - gamma) + max(0, r_T)`` (``B0 = initial_fraction * (1 - gamma) *
    bound``), ``"median"`` by the median non-terminal reward (``B0 = initial_fraction *
    median r``; ``eps_b`` where it is 0 or less); ``None``: by ``scale_basis``."""
    start_floor: float | None = 0.5
    """DualCOIN: the scaled start offset is at least this, also where nothing scales it
    (default ``0.5``, reward shift's constant; ``None``: no floor)."""
    bonus_fraction: float = 0.5
    """DualCOIN's ``bonus_rule="scaled"``: each iteration lowers the values by this many
    value scales; ``"start"``: each bonus is this many start offsets."""
    trigger_options: dict[str, Any] = field(default_factory=dict)
    """Options of the named trigger (e.g. ``{"threshold": 0.1}`` for ``"converged"``)."""
    bonus_rule: str | float = "start"
    """``"start"`` (default: ``bonus_fraction`` start offsets per iteration), ``"scaled"``
    (``bonus_fraction`` value scales), ``"paper"``, ``"reference"`` (the authors' code),
    ``"vanilla"`` or a constant."""
    trigger: str | Trigger = field(default="converged", metadata={"choices": TRIGGER_NAMES})
    """``"converged"`` (default: :class:`~torchrl_coin.coin.ConvergedTrigger`), ``"one-shot"``
    (the authors' code's effective behaviour), ``"dispersion"``, another named trigger or a
    Trigger object."""
    eps_b: float = 0.1
    """DualCOIN: ``eps_b`` of the bonus rules, added to every bonus (and the start offset
    unless ``initial_fraction`` is set)."""
    dispersion_threshold: float = 0.05
    """Dispersion triggers: fire when ``std / |mean|`` of the window's returns is below this."""
    window: int = 10
    """Dispersion triggers: episode returns in the window (at least 2)."""
    min_episodes_between: int = 10
    """Dispersion triggers: episodes between two COIN iterations."""
    max_offset: float | None = None
    """DualCOIN guard: the offset never exceeds this (None: no guard)."""
    max_offset_ratio: float | None = None
    """DualCOIN guard: offset at most this multiple of ``max |r|`` (None: no guard)."""
    loss: str = field(default="auto", metadata={"choices": LOSSES})
    """``"dqn"``: TorchRL's ``DQNLoss`` (taken action only); ``"all-action"``:
    :class:`~torchrl_coin.objectives.AllActionDQNLoss` (the untaken actions regressed to
    the target network too, as the authors' code does); ``"auto"`` (default): ``"dqn"``
    for every strategy (which loss each committed result used is in its README)."""
    other_actions_weight: float = 0.3
    """Weight of the untaken actions' term of the all-action loss (``0`` gives
    ``DQNLoss``'s gradient, ``1`` the authors' loss); not read by ``loss="dqn"``. Default
    ``0.3`` (how it was chosen: ``benchmarks/results/coin_defaults/README.md``)."""
    double_dqn: bool = False
    """``DQNLoss(double_dqn=True)``: the online network picks the bootstrap action."""
    n_steps: int = 1
    """n-step returns through TorchRL's ``MultiStepTransform`` (``1``: one-step)."""
    prioritized: bool = False
    """Prioritized replay (proportional, alpha 0.6, beta 0.4, priorities from the loss's ``td_error``)
    with TorchRL's ``PrioritizedSampler`` (a pure-torch fallback where its C++ extension
    does not load: :func:`~torchrl_coin.replay.prioritized_sampler`)."""
    eval_every: int = 0
    """Greedy evaluation every this many env steps (``0``: none)."""
    eval_episodes: int = 5
    """Episodes per greedy evaluation (separate env, seeded per evaluation)."""
    num_threads: int = 1
    """torch threads (1 is fastest for small MLPs and lets two runs share 2 cores)."""
    device: str = "cpu"
    """Where the Q-network, the loss and the optimizer live and learn: ``"cpu"``,
    ``"cuda"``, ``"cuda:0"``, ... or ``"auto"`` (``"cuda"`` where available, else
    ``"cpu"``). The env, the collector's output and the replay buffer stay on the CPU; each
    minibatch is moved to the device (TorchRL's sota DQN layout)."""
    compile: bool = False
    """``torch.compile`` the update step (loss, backward, Adam, target update), as
    TorchRL's sota DQN recipe does. Needs a C++ compiler on the CPU; the first updates
    pay the compilation (seconds)."""
    compile_mode: str | None = field(default=None, metadata={"choices": COMPILE_MODES})
    """``torch.compile``'s ``mode`` with ``compile`` (``None``: torch's default)."""
    fast: bool = True
    """Fast paths with the same algorithm (see ``benchmarks/results/throughput``): fused
    Adam, the target update in one foreach call (:class:`~torchrl_coin.training.PolyakUpdate`), float subnormals flushed to zero
    during the run (:mod:`~torchrl_coin.training.denormals`), integer action encoding, a
    lean greedy acting module, only the keys the loss reads kept in the replay buffer,
    stored through :class:`~torchrl_coin.training._fast_buffer.LeafwiseTensorStorage` and drawn by
    :class:`~torchrl_coin.training._fast_buffer.DirectSampleReplayBuffer`, the updates of one
    collected batch drawn in one ``rb.sample`` call, collector bookkeeping off. The
    loss is TorchRL's ``DQNLoss`` either way. ``False`` runs the plain TorchRL pipeline
    (same targets, unfused Adam, ``SoftUpdate``)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form tags written to the result (not read by the loop)."""

    # the fields' signature (set below the class), not __new__'s (*args, **kwargs)
    __signature__: ClassVar[inspect.Signature]

    def __new__(cls, *args: Any, **kwargs: Any) -> DQNConfig:
        # a removed field: a clear error naming its spelling now, not the dataclass's
        # "unexpected keyword argument"
        for name in REMOVED_SETTINGS:
            if name in kwargs:
                raise removed_setting_error(name, kwargs[name])
        return super().__new__(cls)

    def validate(self) -> None:
        if self.loss not in LOSSES:
            raise ValueError(f"DQNConfig: unknown loss {self.loss!r}; choose one of {LOSSES}.")
        if self.strategy not in strategy_names():
            raise ValueError(
                f"DQNConfig: unknown strategy {self.strategy!r}; choose one of "
                f"{strategy_names()} (or register one with register_strategy)."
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
        if not self.hidden or any(
            isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden
        ):
            raise ValueError(
                f"DQNConfig: hidden must be one or more layer sizes >= 1, got {self.hidden!r}."
            )
        for name, low in (
            ("window", 2),
            ("min_episodes_between", 0),
            ("learning_starts", 0),
            ("seed", 0),
            ("num_threads", 1),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"DQNConfig: {name} must be an integer >= {low}, got {v!r}.")
        if not isinstance(self.bonus_rule, (int, float)) or isinstance(self.bonus_rule, bool):
            if self.bonus_rule not in ("paper", "reference", "vanilla", "scaled", "start"):
                raise ValueError(
                    f"DQNConfig: unknown bonus_rule {self.bonus_rule!r}; use 'paper', "
                    "'reference', 'vanilla', 'scaled', 'start' or a number >= 0 (a constant "
                    "bonus)."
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
                "or None (the strategy's default)."
            )
        if self.terminal_cap not in CAP_STATISTICS:
            raise ValueError(
                f"DQNConfig: unknown terminal_cap {self.terminal_cap!r}; use one of "
                f"{CAP_STATISTICS}."
            )
        if not isinstance(self.terminal_ending_floor, bool):
            raise ValueError(
                f"DQNConfig: terminal_ending_floor must be a bool, got {self.terminal_ending_floor!r}."
            )
        if not isinstance(self.terminal_iteration_charge, bool):
            raise ValueError(
                "DQNConfig: terminal_iteration_charge must be a bool, got "
                f"{self.terminal_iteration_charge!r}."
            )
        self._check_terminal_option(
            "absorbing_clock", ABSORBING_CLOCKS, "absorbing", "paces the learned absorbing value"
        )
        if self.initial_fraction is not None:
            _check_number("initial_fraction", self.initial_fraction, low=0.0)
        _check_number("bonus_fraction", self.bonus_fraction, low=0.0)
        if self.start_floor is not None:
            _check_number("start_floor", self.start_floor, low=0.0)
        if self.start_basis not in START_BASES:
            raise ValueError(
                f"DQNConfig: unknown start_basis {self.start_basis!r}; use one of {START_BASES}."
            )
        if self.scale_basis not in SCALE_BASES:
            raise ValueError(
                f"DQNConfig: unknown scale_basis {self.scale_basis!r}; use one of {SCALE_BASES}."
            )
        resolve_device(self.device)
        if not isinstance(self.compile, bool):
            raise ValueError(f"DQNConfig: compile must be a bool, got {self.compile!r}.")
        if self.compile_mode is not None and self.compile_mode not in COMPILE_MODES:
            raise ValueError(
                f"DQNConfig: unknown compile_mode {self.compile_mode!r}; use one of "
                f"{COMPILE_MODES} or None (torch's default)."
            )
        if self.compile_mode is not None and not self.compile:
            raise ValueError(
                f"DQNConfig: compile_mode={self.compile_mode!r} is torch.compile's mode; it "
                "needs compile=True (--compile)."
            )
        if not isinstance(self.trigger_options, dict):
            raise ValueError(
                f"DQNConfig: trigger_options must be a dict, got {self.trigger_options!r}."
            )

    def _check_terminal_option(
        self, name: str, choices: tuple[str, ...], terminal: str, what: str
    ) -> None:
        """An option of one terminal mode: one of ``choices``, and other than its first
        (the default) only with ``terminal``."""
        value = getattr(self, name)
        if value not in choices:
            raise ValueError(f"DQNConfig: unknown {name} {value!r}; use one of {choices}.")
        if value != choices[0] and self.terminal != terminal:
            raise ValueError(f"DQNConfig: {name}={value!r} {what}; it needs terminal={terminal!r}.")


_init_signature = inspect.signature(DQNConfig.__init__)
DQNConfig.__signature__ = _init_signature.replace(
    parameters=list(_init_signature.parameters.values())[1:]  # without self
)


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


def resolved_loss(config: DQNConfig) -> str:
    """The loss a config trains with: ``"dqn"`` or ``"all-action"`` (``"auto"`` resolved)."""
    if config.loss == "auto":
        return get_strategy(config.strategy).default_loss
    return config.loss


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
