"""Dual-COIN: the COIN controller for DQN-style learners (paper, Section 5)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_coin._numbers import check_positive_int
from torchrl_coin.coin._checks import (
    _check_gammas,
    _make_start,
    _start_offset,
    check_can_iterate,
    check_parts,
)
from torchrl_coin.coin._dual_layout import checked_offset, nested_state
from torchrl_coin.coin._dual_signals import SignalTracker
from torchrl_coin.coin._dual_values import ConvergenceMeter, ValueReader
from torchrl_coin.coin._presets import from_loss, paper, reference
from torchrl_coin.coin._removed import rejects_removed_keywords
from torchrl_coin.coin.bonus import (
    BonusRule,
    CappedBonus,
    ScaledBonus,
    StartBonus,
    make_bonus_rule,
)
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.iteration import COINIteration, OffsetTarget
from torchrl_coin.coin.keys import COINKeys
from torchrl_coin.coin.probes import BufferWindow, ValueProbe
from torchrl_coin.coin.scale import MEDIAN_SAMPLE, RewardScale
from torchrl_coin.coin.start import ScaledStart
from torchrl_coin.coin.trainer_hook import TrainerHook
from torchrl_coin.coin.trigger_names import make_trigger
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["DualCOIN"]


class DualCOIN(TrainerHook):
    r"""Dual-COIN controller: decides COIN iterations and raises a reward offset.

    Dual-COIN (paper, Section 5) makes values optimistic again by lowering the reward:
    the learner sees ``r - B`` through a :class:`~torchrl_coin.RewardOffset` in the replay
    buffer, and each COIN iteration raises ``B`` by a bonus ``b``. By Lemma 2 every
    Q-value drops by ``b / (1 - gamma)``, so actions the greedy policy has not tried
    recently look optimistic. An iteration has three parts: a **trigger** (when, a
    :class:`~torchrl_coin.coin.Trigger`), a **bonus rule** (how much, a
    :class:`~torchrl_coin.coin.BonusRule`) and the **target**, the offset.

    Build it with :meth:`from_loss` (the recommended configuration), :meth:`paper` (the
    paper's dual-COIN) or :meth:`reference` (the authors' code's behaviour). In a
    hand-written loop call :meth:`observe` on each collected batch, :meth:`observe_loss`
    after each update and :meth:`step` once per batch; on a TorchRL
    :class:`~torchrl.trainers.Trainer`, :meth:`register` it. :doc:`/defaults` says what
    the defaults do and why.

    Args:
        reward_offset (RewardOffset): the offset transform of the replay buffer (its
            ``gamma`` is set to the controller's where it has none).
        value_network: the Q-value network (e.g. a ``QValueActor``) that writes
            ``action_value``; run in ``no_grad`` on states from the replay buffer.
        replay_buffer: the replay buffer of visited states (``S_eta``); may be ``None``
            when neither the bonus rule nor the trigger reads Q-values.

    Keyword Args:
        gamma (float): discount factor of the loss, in ``[0, 1)``.
        trigger (str or Trigger, optional): when: ``"converged"`` (default:
            :class:`~torchrl_coin.coin.ConvergedTrigger`), ``"converged-once"``,
            ``"dispersion"``, ``"greedy-td"``, ``"one-shot"`` (each a trigger with its
            defaults) or a trigger object, which carries its own options (e.g.
            ``DispersionTrigger(window=5)``).
        bonus_rule (str, float or BonusRule, optional): how much: ``"start"`` (default:
            half the start offset, :class:`~torchrl_coin.coin.StartBonus`), ``"scaled"``,
            ``"reference"``, ``"vanilla"``, a number (a constant bonus) or a rule, e.g.
            the paper's ``b_dual``, ``DualBonus(gamma, horizon=T)``
            (:func:`~torchrl_coin.coin.make_bonus_rule`).
        start (ScaledStart, float or None, optional): where the offset begins:
            ``"scaled"`` (default: ``ScaledStart()``, the offset set on the median per-step
            reward once learning has begun), a :class:`~torchrl_coin.coin.ScaledStart`, a
            number (the offset at construction, no scaled start) or ``None`` (no scaled
            start: the offset the RewardOffset holds, or ``0.1`` where it holds none).
        loss_module (optional): the TorchRL loss; its gamma is checked and the converged
            trigger runs it (without gradients) on the latest transitions.
        guard (OffsetGuard, optional): limits on the offset. Defaults to none.
        keys (COINKeys, optional): where the signals are read (TorchRL's keys by default).
        num_states (int, optional): size of the ``S_eta`` sample. Defaults to ``1024``.
        seed (int, optional): seed of the controller's state sampling. Defaults to ``0``.

    A keyword of the former constructor (``horizon``, ``eps_b``, ``window``,
    ``initial_fraction``, ...) raises a ``ValueError`` that names its new spelling.

    The controller is made of parts that each own their state: the
    :class:`~torchrl_coin.coin.COINIteration` (trigger, bonus rule, and the
    :class:`~torchrl_coin.coin.OffsetTarget` through which every write of the offset
    goes), the start rule, the signal tracker (counters), the scale tracker, the
    state reader (its generator) and the convergence meter (the probe set, owned by
    the converged trigger that reads it).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> from torchrl_coin.coin import DispersionTrigger, OneShotTrigger
        >>> offset = RewardOffset(terminal="plain")
        >>> trigger = OneShotTrigger(DispersionTrigger(window=2, min_episodes_between=2))
        >>> coin = DualCOIN(offset, None, None, gamma=0.99, bonus_rule=0.5,
        ...                 trigger=trigger, start=None)
        >>> round(float(offset.offset), 4)  # starts at 0.1, the reference's eps_b
        0.1
        >>> batch = TensorDict({"next": {
        ...     "episode_reward": torch.tensor([[20.0], [0.0], [20.2]]),
        ...     "done": torch.tensor([[True], [False], [True]]),
        ...     "reward": torch.ones(3, 1), "terminated": torch.zeros(3, 1, dtype=torch.bool)}},
        ...     batch_size=[3])
        >>> coin.observe(batch)
        >>> coin.step(), coin.iterations, round(float(offset.offset), 4)
        (0.5, 1, 0.6)
    """

    @rejects_removed_keywords("DualCOIN")
    def __init__(
        self,
        reward_offset: RewardOffset,
        value_network: Any,
        replay_buffer: Any,
        *,
        gamma: float,
        trigger: str | Trigger = "converged",
        bonus_rule: str | float | BonusRule = "start",
        start: ScaledStart | float | str | None = "scaled",
        loss_module: Any = None,
        guard: OffsetGuard | None = None,
        keys: COINKeys | None = None,
        num_states: int = 1024,
        seed: int = 0,
    ) -> None:
        check_parts(reward_offset, value_network, guard, keys)
        self.gamma = _check_gammas(gamma, reward_offset, loss_module)
        check_positive_int("DualCOIN", "num_states", num_states)
        trig = make_trigger(trigger)
        self.start = _make_start(start)
        initial = _start_offset(reward_offset, start, self.start)
        basis = self.start.basis if self.start is not None else None
        # the median start reads the median of the first MEDIAN_SAMPLE per-step rewards:
        # the RewardOffset's (written to the buffer) where it keeps one, else its own
        shares_median = basis == "median" and reward_offset.cap == "median"
        self.scale = RewardScale(
            sample_size=MEDIAN_SAMPLE if basis == "median" and not shares_median else 0,
            median=reward_offset.median_step_reward if shares_median else None,
        )
        #: the value scale the converged trigger's measurements and ``"scaled"`` are in
        self.scale_basis = self.start.scale_basis if self.start is not None else "return"
        rule = make_bonus_rule(bonus_rule, gamma=self.gamma, basis=self.scale_basis)
        rule.bind(self.gamma, self.scale)
        base_rule = rule.rule if isinstance(rule, CappedBonus) else rule
        check_can_iterate(base_rule, rule, trig, self.start, value_network, replay_buffer)
        if reward_offset.gamma is None:  # its terminal value needs the loss's discount
            reward_offset.gamma = self.gamma
        self.reward_offset = reward_offset
        self.loss_module = loss_module
        self.guard = guard if guard is not None else OffsetGuard()
        self.keys = keys if keys is not None else COINKeys()
        # every write of the offset buffer goes through this one target
        self.target = OffsetTarget(reward_offset)
        self.coin = COINIteration(trig, rule, self.target)
        self.values = ValueReader(
            value_network, replay_buffer, num_states, seed, self.keys.action_value
        )
        self.meter = ConvergenceMeter(
            trig, self.values, reward_offset, loss_module, self.keys.td_error
        )
        # the window of recent transitions: the buffer's latest, where its layout says
        # which they are (nothing copied per batch), else copies of the observed batches
        if trig.uses_convergence:
            self.meter.probe.read_window_from(BufferWindow.of(replay_buffer, self.meter.recent))
        # the reward and return scale is read from every collected batch only where a part
        # uses it (the per-step loop of the other configurations does not pay for it)
        tracks_scale = (
            self.guard.max_offset_ratio is not None
            or self.start is not None
            or trig.uses_convergence
            or isinstance(base_rule, (ScaledBonus, StartBonus))
        )
        self.signals = SignalTracker(
            self.keys,
            trig,
            self.scale,
            self.meter.probe,
            reward_offset,
            loss_module,
            tracks_scale=tracks_scale,
            reads_terminated=basis is not None,
            recent=self.meter.recent,
            keeps_window=trig.uses_convergence and self.meter.probe.window_source is None,
        )
        self.history: list[tuple[int, float, float]] = []  # (frames, bonus, offset after)
        self._iteration_hooks: list[Callable[[float], Any]] = []
        # a step was made with the start set and a trigger that decides only on the
        # meter's measurements: until the next one is due, a step changes nothing
        self._between_checks = False
        self.target.set(initial)

    from_loss = classmethod(from_loss)
    paper = classmethod(paper)
    reference = classmethod(reference)

    # ------------------------------------------------------------ properties
    @property
    def trigger(self) -> Trigger:
        return self.coin.trigger

    @property
    def bonus_rule(self) -> BonusRule:
        return self.coin.bonus_rule

    @property
    def iterations(self) -> int:
        """Number of COIN iterations performed."""
        return self.coin.iterations

    @property
    def offset(self) -> float:
        """The current cumulative offset ``B``."""
        return self.target.value

    @property
    def value_network(self) -> Any:
        return self.values.value_network

    @property
    def replay_buffer(self) -> Any:
        return self.values.replay_buffer

    @property
    def probe(self) -> ValueProbe:
        """The probe set of visited states (the converged trigger's, where there is one)."""
        return self.meter.probe

    @property
    def frames(self) -> int:
        """Env steps observed."""
        return self.signals.frames

    @property
    def episodes(self) -> int:
        """Episodes that ended."""
        return self.signals.episodes

    @property
    def updates(self) -> int:
        """Learner updates counted by :meth:`observe_loss`."""
        return self.signals.updates

    @property
    def initialised(self) -> bool:
        """Whether the start offset is set (always, without a scaled start)."""
        return self.start is None or self.start.ready

    @property
    def offset_limit(self) -> float | None:
        """The largest offset the guard allows now (``None``: no limit)."""
        if self.guard.max_offset is None and self.guard.max_offset_ratio is None:
            return None  # no limit, and no read of the reward scale
        return self.guard.limit(self.reward_scale)

    @property
    def reward_scale(self) -> float:
        """``max |r|`` observed so far."""
        return self.scale.reward_scale

    # ------------------------------------------------------------- signals
    def observe(self, batch: TensorDictBase) -> None:
        """Reads a collected batch: env steps, rewards and the returns of episodes that ended.

        Returns are read at ``keys.episode_reward`` where ``keys.done`` is true, in
        storage order (so several episodes ending in one batch of a vectorised env
        all count). Nothing waits for a device: the frames are counted at once, and copies
        of the rewards, done flags, returns and terminal flags (of a one-frame batch on the
        CPU, their values) are kept until a decision or a
        read needs them (a trigger's check in :meth:`step`, :attr:`episodes`,
        :attr:`reward_scale`, :meth:`metrics`, :meth:`state_dict`) or 256 frames are
        pending; they are then checked and handed over in one vectorised pass
        (:meth:`SignalTracker.fold <torchrl_coin.coin._dual_signals.SignalTracker.fold>`),
        with the numbers a hand-over at each batch would give. A missing key or a
        non-scalar reward raises here; a NaN or infinite reward raises a ``ValueError``
        at that fold (in the call that made it), naming the frames that held it, before
        any state changes.
        """
        self.signals.observe(batch)

    def observe_loss(self, sample: TensorDictBase | None = None) -> None:
        """Counts one learner update; call it after each update, with the sampled batch
        (:meth:`SignalTracker.observe_loss <torchrl_coin.coin._dual_signals.SignalTracker.observe_loss>`
        says what it reads)."""
        self.signals.observe_loss(sample)

    def sample_states(self, num_states: int | None = None) -> TensorDictBase | None:
        """Stored transitions for ``S_eta`` (see :class:`ValueReader`)."""
        return self.values.sample_states(num_states)

    def q_values(self) -> torch.Tensor | None:
        """Q-values ``[N, num_actions]`` of a sample of visited states (``None`` if the buffer is empty)."""
        return self.values.q_values()

    def probe_value(self) -> float | None:
        """Mean of ``max_a Q(s, a)`` over a fixed probe set of visited states (drawn once)."""
        return self.meter.probe_value()

    def recent_td_error(self) -> float | None:
        """Mean ``|TD error|`` of the last collected transitions, with the current offset.

        With a ``loss_module``, the loss is run (without gradients) on those transitions,
        their rewards shifted by the ``RewardOffset``; without one, the mean of the last
        100 TD errors reported to :meth:`observe_loss` stands in.
        """
        return self.meter.recent_td_error()

    @staticmethod
    def value_scale(q_values: torch.Tensor | None) -> float | None:
        """Mean of ``|max_a Q(s, a)|`` over the sampled states: what TD errors are compared with."""
        if q_values is None or q_values.numel() == 0:
            return None
        return float(q_values.max(-1).values.abs().mean())

    # ------------------------------------------------------------- iteration
    def step(self) -> float | None:
        """Performs a COIN iteration if the trigger fires; returns the bonus added or ``None``.

        With a :class:`~torchrl_coin.coin.OffsetGuard`, the bonus is cut so that
        the offset stays within :attr:`offset_limit`; at the limit no iteration happens.
        With a trigger that decides only on the converged trigger's measurements, a step
        between two measurements returns at once.
        """
        if self._between_checks and self.signals.frames < self.meter.next_check:
            return None  # nothing can happen before the next measurement
        start = self.start
        if start is not None and not start.ready:
            if self.signals.updates > 0:
                start.apply(self.scale, self.gamma, self.target, self.guard)
            return None
        self.reward_offset.mark_charge_base()  # iterations may begin from this offset
        trigger = self.coin.trigger
        if trigger.uses_episodes:
            self.signals.fold()  # the trigger reads the returns of the batches observed
        if trigger.uses_convergence:
            self.meter.measure(
                self.signals.frames,
                self.signals.updates,
                self.scale,
                lambda: self.scale.value_scale(self.gamma, self.scale_basis),
            )
        limit = self.offset_limit
        if limit is not None and self.offset >= limit:
            # the trigger was not asked: a measurement may still wait for a higher limit
            self._between_checks = False
            return None
        before = self.offset
        bonus = self.coin.step(self.q_values, self.value_scale)
        self._between_checks = trigger.decides_at_checks
        if bonus is None:
            return None
        if limit is not None and self.offset > limit:
            self.target.set(limit)
            bonus = limit - before
            self.coin.last_bonus = bonus
        trigger.observe_bonus(
            self.meter.iteration_drop(
                before, bonus, self.gamma, self.signals.frames, self.signals.episodes
            )
        )
        self.history.append((self.signals.frames, bonus, self.offset))
        self.meter.mark_optimism(bonus, self.gamma)
        for hook in self._iteration_hooks:
            hook(bonus)
        return bonus

    def register_iteration_hook(self, hook: Callable[[float], Any]) -> None:
        """Calls ``hook(bonus)`` after every COIN iteration (e.g. a loss's
        :meth:`~torchrl_coin.objectives.SnapshotAnchorDQNLoss.take_snapshot`). Hooks are
        not part of :meth:`state_dict`: register them again after a resume."""
        if not callable(hook):
            raise ValueError(
                f"DualCOIN.register_iteration_hook: hook must be callable, got {hook!r}."
            )
        self._iteration_hooks.append(hook)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(offset={self.offset:.4f}, iterations={self.iterations}, "
            f"trigger={type(self.trigger).__name__}, bonus_rule={type(self.bonus_rule).__name__})"
        )

    # ------------------------------------------------------------- loggers, checkpoints
    def metrics(self) -> dict[str, float]:
        """State for loggers: ``{"coin/offset", "coin/last_bonus", "coin/iterations", ...}``.

        Every value is a float, so ``logger.log_scalar(name, value, step)`` takes it.
        """
        self.signals.fold()
        out = {
            "coin/offset": self.offset,
            "coin/iterations": float(self.iterations),
            "coin/episodes": float(self.episodes),
            "coin/updates": float(self.updates),
        }
        if self.signals.tracks_scale:
            out["coin/value_scale"] = self.scale.value_scale(self.gamma, self.scale_basis)
        if self.iterations:
            out["coin/last_bonus"] = float(self.coin.last_bonus)
        if self.reward_offset.terminal == "absorbing":
            out["coin/absorbing_value"] = float(self.reward_offset.absorbing_value)
        if self.reward_offset.terminal == "capped":
            out["coin/step_reward_cap"] = float(self.reward_offset.step_reward_cap)
        for k, v in self.meter.optimism.last.items():
            out[f"coin/{k}"] = float(v)
        for k, v in self.trigger.metrics().items():
            out[f"coin/{k}"] = float(v)
        return {k: v for k, v in out.items() if math.isfinite(v)}

    def log(self, logger: Any, step: int | None = None) -> None:
        """Writes :meth:`metrics` to a TorchRL logger (``logger.log_scalar``)."""
        for name, value in self.metrics().items():
            logger.log_scalar(name, value, step=step if step is not None else self.frames)

    def state_dict(self) -> dict[str, Any]:
        """The controller's state, each part's own: the offset it sets, the iteration
        (trigger with its probe set, bonus state), counters, start, observed scale,
        measurements, history and the sampling generator.

        The statistics of the :class:`~torchrl_coin.RewardOffset` (its cap, median
        sample, ending floor, absorbing value, charge base) are the transform's own: they
        are in its ``state_dict()``, so in the replay buffer's (``ReplayBuffer.state_dict()``
        holds its transforms'). This state and the buffer's restore a run that continues
        bit for bit."""
        return {
            "offset": self.reward_offset.offset.detach().cpu().clone(),
            "coin": self.coin.state_dict(),
            "signals": self.signals.state_dict(),
            "start": None if self.start is None else self.start.state_dict(),
            "scale": self.scale.state_dict(),
            "meter": self.meter.state_dict(),
            "values": self.values.state_dict(),
            "history": [list(h) for h in self.history],
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`; a non-finite or non-scalar offset raises before any
        state changes. Checkpoints of the former flat layout (counters, probe, generator
        at the top level; copies of the transform's ``absorbing_value`` and
        ``step_reward_cap``) still load."""
        offset = checked_offset(state_dict.get("offset"))
        state = nested_state(state_dict)
        self._between_checks = False
        if state.get("probe") is not None:  # the flat layout kept the probe set here
            self.meter.probe.load_state_dict(state["probe"])
        self.coin.load_state_dict(state.get("coin", {}))
        self.signals.load_state_dict(state["signals"])
        if self.start is not None:
            self.start.load_state_dict(state.get("start") or {})
        scale = state.get("scale")
        if scale is None:  # checkpoints from before the RewardScale tracker
            scale = {"max_abs_reward": state.get("reward_scale", 0.0)}
        self.scale.load_state_dict(scale)
        self.meter.load_state_dict(dict(state.get("meter", {})))
        for name in ("absorbing_value", "step_reward_cap"):  # older checkpoints held copies
            if state.get(name) is not None:
                with torch.no_grad():
                    getattr(self.reward_offset, name).copy_(torch.as_tensor(state[name]))
        self.history = [tuple(h) for h in state.get("history", [])]
        self.values.load_state_dict(state.get("values", {}))
        if offset is not None:
            self.target.load(offset)
