"""Dual-COIN: the COIN controller for DQN-style learners (paper, Section 5)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_coin.coin._checks import (
    _check_counts,
    _check_discrete,
    _check_gammas,
    _check_not_distributional,
    _find_offset,
    _resolve_initial_offset,
    _trigger_options,
    loss_discount,
)
from torchrl_coin.coin._dual_signals import BatchSignals
from torchrl_coin.coin._dual_state import DualState
from torchrl_coin.coin._dual_values import ValueReadout, find_converged
from torchrl_coin.coin.bonus import (
    BonusRule,
    CappedBonus,
    ScaledBonus,
    StartBonus,
    make_bonus_rule,
)
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.guards import OffsetGuard
from torchrl_coin.coin.iteration import COINIteration, OffsetTarget
from torchrl_coin.coin.keys import COINKeys
from torchrl_coin.coin.optimism import OptimismGap
from torchrl_coin.coin.probes import ValueProbe
from torchrl_coin.coin.scale import MEDIAN_SAMPLE, START_BASES, RewardScale
from torchrl_coin.coin.trainer_hook import TrainerHook
from torchrl_coin.coin.triggers import Trigger, _check_nonnegative, make_trigger
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["DualCOIN"]


class DualCOIN(BatchSignals, ValueReadout, DualState, TrainerHook):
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
        horizon (int, optional): the horizon ``T`` of ``b_dual`` (``bonus_rule="paper"``).
        eps_b (float, optional): ``eps_b`` of the bonus rules and the initial offset.
            Defaults to ``0.1``.
        dispersion_threshold, window, min_episodes_between (optional): shortcuts for
            the dispersion triggers' ``trigger_options``.
        bonus_rule (str, float or BonusRule, optional): ``"start"`` (default:
            ``bonus_fraction`` of the start offset), ``"paper"`` (``b_dual``),
            ``"reference"``, ``"scaled"``, ``"vanilla"``, a number or a rule
            (:func:`~torchrl_coin.coin.make_bonus_rule`).
        bonus_fraction (float, optional): the share of ``"start"`` / ``"scaled"``.
            Defaults to ``0.5``.
        initial_offset (float, optional): the offset at construction; ``None`` (default)
            keeps an offset already set on the ``RewardOffset``, else ``eps_b``.
        initial_fraction (float, optional): once learning has begun and a non-zero reward
            was seen, the offset is set to this many value scales (the scaled start).
            Defaults to ``1.0``; ``None``: no scaled start.
        scale_basis (str, optional): ``"return"`` (default) or ``"reward"``: the value
            scale of the scaled start and bonus (:class:`~torchrl_coin.coin.RewardScale`).
        start_basis (str, optional): what sizes the scaled start: ``"median"`` (default:
            the median non-terminal reward of the first 10,000 steps), ``"nonterminal"``,
            ``"bound"``, or ``None`` (``scale_basis``).
        start_floor (float, optional): the least start offset. Defaults to ``0.5``;
            ``None``: no floor.
        trigger (str or Trigger, optional): ``"converged"`` (default), ``"converged-once"``,
            ``"dispersion"``, ``"one-shot"`` or a trigger object.
        trigger_options (dict, optional): keyword arguments of the named trigger.
        loss_module (optional): the TorchRL loss; its gamma is checked and the converged
            trigger runs it (without gradients) on the latest transitions.
        num_states (int, optional): size of the ``S_eta`` sample. Defaults to ``1024``.
        num_probe (int, optional): size of the converged trigger's probe set.
            Defaults to ``256``.
        guard (OffsetGuard, optional): limits on the offset. Defaults to none.
        keys (COINKeys, optional): where the signals are read (TorchRL's keys by default).
        seed (int, optional): seed of the controller's state sampling. Defaults to ``0``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> offset = RewardOffset(terminal="plain")
        >>> coin = DualCOIN(offset, None, None, gamma=0.99, bonus_rule=0.5,
        ...                 trigger="one-shot", window=2, min_episodes_between=2,
        ...                 initial_fraction=None)
        >>> round(float(offset.offset), 4)  # starts at eps_b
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

    def __init__(
        self,
        reward_offset: RewardOffset,
        value_network: Any,
        replay_buffer: Any,
        *,
        gamma: float,
        horizon: int | None = None,
        eps_b: float = 0.1,
        dispersion_threshold: float | None = None,
        window: int | None = None,
        min_episodes_between: int | None = None,
        bonus_rule: str | float | BonusRule = "start",
        bonus_fraction: float = 0.5,
        initial_offset: float | None = None,
        initial_fraction: float | None = 1.0,
        scale_basis: str = "return",
        start_basis: str | None = "median",
        start_floor: float | None = 0.5,
        trigger: str | Trigger = "converged",
        trigger_options: dict[str, Any] | None = None,
        loss_module: Any = None,
        num_states: int = 1024,
        num_probe: int = 256,
        guard: OffsetGuard | None = None,
        keys: COINKeys | None = None,
        seed: int = 0,
    ) -> None:
        if not isinstance(reward_offset, RewardOffset):
            raise ValueError(
                "DualCOIN: reward_offset must be a torchrl_coin.RewardOffset (the transform of "
                f"your replay buffer), got {type(reward_offset).__name__}."
            )
        self.gamma = _check_gammas(gamma, reward_offset, loss_module)
        eps_b = _check_nonnegative("DualCOIN", "eps_b", eps_b)
        _check_counts(horizon=horizon, num_states=num_states, num_probe=num_probe)
        if guard is not None and not isinstance(guard, OffsetGuard):
            raise ValueError(f"DualCOIN: guard must be an OffsetGuard or None, got {guard!r}.")
        if keys is not None and not isinstance(keys, COINKeys):
            raise ValueError(f"DualCOIN: keys must be a COINKeys or None, got {keys!r}.")
        if initial_fraction is not None:
            initial_fraction = _check_nonnegative("DualCOIN", "initial_fraction", initial_fraction)
        if start_floor is not None:
            start_floor = _check_nonnegative("DualCOIN", "start_floor", start_floor)
        _check_discrete(value_network)
        _check_not_distributional(value_network)
        trig = make_trigger(
            trigger,
            **_trigger_options(
                trigger, trigger_options, dispersion_threshold, window, min_episodes_between
            ),
        )
        # the median start reads the median of the first MEDIAN_SAMPLE per-step rewards:
        # the RewardOffset's (written to the buffer) where it keeps one, else its own
        shares_median = start_basis == "median" and reward_offset.cap == "median"
        self.scale = RewardScale(
            sample_size=MEDIAN_SAMPLE if start_basis == "median" and not shares_median else 0,
            median=reward_offset.median_step_reward if shares_median else None,
        )
        rule = make_bonus_rule(
            bonus_rule,
            gamma=self.gamma,
            horizon=horizon,
            eps_b=eps_b,
            scale=self.scale,
            fraction=bonus_fraction,
            basis=scale_basis,
        )
        base_rule = rule.rule if isinstance(rule, CappedBonus) else rule
        if isinstance(base_rule, StartBonus) and initial_fraction is None:
            raise ValueError(
                "DualCOIN: bonus_rule='start' sizes each bonus by the start offset that a "
                "scaled start sets, and initial_fraction=None asks for no scaled start, so "
                "no iteration could ever add anything. Pass initial_fraction=1.0 (the "
                "default), or a bonus_rule that does not need a start (a number, 'scaled', "
                "'paper' or 'reference')."
            )
        self.scale_basis = scale_basis
        self.scale.value_scale(self.gamma, scale_basis)  # checks the basis
        if start_basis not in START_BASES:
            raise ValueError(
                "DualCOIN: start_basis must be None (the scale_basis), 'nonterminal', "
                f"'bound' or 'median', got {start_basis!r}."
            )
        self.start_basis = start_basis
        if rule.needs_q_values and (value_network is None or replay_buffer is None):
            raise ValueError(
                "DualCOIN: this bonus rule reads Q-values of visited states, so it needs the "
                "value_network and the replay_buffer; pass both, or a constant bonus_rule."
            )
        if trig.uses_convergence and (value_network is None or replay_buffer is None):
            raise ValueError(
                "DualCOIN: the converged trigger measures the values of probe states from the "
                "replay buffer, so it needs the value_network and the replay_buffer."
            )
        initial_offset = _resolve_initial_offset(reward_offset, initial_offset, eps_b)

        if reward_offset.gamma is None:  # its terminal value needs the loss's discount
            reward_offset.gamma = self.gamma
        self.reward_offset = reward_offset
        self.value_network = value_network
        self.replay_buffer = replay_buffer
        self.loss_module = loss_module
        self.horizon = horizon
        self.eps_b = eps_b
        self.num_states = num_states
        self.num_probe = num_probe
        self.initial_fraction = initial_fraction
        self.start_floor = start_floor
        self.guard = guard if guard is not None else OffsetGuard()
        # the reward and return scale is read from every collected batch only where a part
        # uses it (the per-step loop of the other configurations does not pay for it)
        self._tracks_scale = (
            self.guard.max_offset_ratio is not None
            or initial_fraction is not None
            or trig.uses_convergence
            or isinstance(base_rule, (ScaledBonus, StartBonus))
        )
        self.keys = keys if keys is not None else COINKeys()
        self._next_subkeys = self.keys.next_subkeys()
        # every write of the offset buffer goes through this one target
        self.target = OffsetTarget(reward_offset)
        self.coin = COINIteration(trig, rule, self.target)
        # the converged trigger inside ``trig`` (if any) sets how often it is measured,
        # how many recent transitions it reads and what an iteration's drop is
        settings = find_converged(trig) or ConvergedTrigger()
        self._check_every = settings.check_every
        self._recent = settings.recent
        self._value_drop = settings.value_drop
        self._bootstrap = settings.bootstrap
        self.generator = torch.Generator().manual_seed(int(seed))
        self.frames = 0
        self.episodes = 0
        self.updates = 0
        self.initialised = initial_fraction is None  # the scaled start offset is set
        self.history: list[tuple[int, float, float]] = []  # (frames, bonus, offset after)
        self._pending_sample: TensorDictBase | None = None
        self.probe = ValueProbe(num_probe)  # the converged trigger's measurements
        self.optimism = OptimismGap()  # the probe set's optimism gap since the last iteration
        self._iteration_hooks: list[Callable[[float], Any]] = []
        self._next_check = 0
        self.target.set(initial_offset)

    @classmethod
    def from_loss(
        cls,
        loss_module: Any,
        replay_buffer: Any,
        reward_offset: RewardOffset | None = None,
        **kwargs: Any,
    ) -> DualCOIN:
        """Builds the controller from a TorchRL loss: its discount and its value network.

        ``gamma`` is read from the loss's value estimator (call
        ``loss.make_value_estimator(gamma=...)`` first) and the value network is the
        loss's; the ``reward_offset`` defaults to the first :class:`RewardOffset` among
        the replay buffer's transforms. Other keyword arguments go to the constructor.

        Examples:
            >>> from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
            >>> from torchrl.modules import MLP, QValueActor
            >>> from torchrl.objectives import DQNLoss
            >>> from torchrl_coin import DualCOIN, RewardOffset
            >>> qnet = QValueActor(MLP(in_features=4, out_features=2, num_cells=[8]),
            ...                    in_keys=["observation"], spec=OneHot(2))
            >>> loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
            >>> loss.make_value_estimator(gamma=0.98)
            >>> rb = ReplayBuffer(storage=LazyTensorStorage(1000), transform=RewardOffset())
            >>> coin = DualCOIN.from_loss(loss, rb)
            >>> coin.gamma, coin.reward_offset is rb.transform[0]
            (0.98, True)
        """
        gamma = loss_discount(loss_module)
        if gamma is None:
            raise ValueError(
                "DualCOIN.from_loss: the loss has no value estimator with a gamma; call "
                "loss.make_value_estimator(gamma=...) first, or use DualCOIN(..., gamma=...)."
            )
        if "gamma" in kwargs and not math.isclose(float(kwargs["gamma"]), gamma, rel_tol=1e-6):
            raise ValueError(
                f"DualCOIN.from_loss: gamma={kwargs['gamma']} differs from the loss's "
                f"gamma={gamma}; leave gamma out, it is read from the loss."
            )
        kwargs.pop("gamma", None)
        if reward_offset is None:
            reward_offset = _find_offset(replay_buffer)
        value_network = getattr(loss_module, "value_network", None)
        if value_network is None:
            raise ValueError("DualCOIN.from_loss: the loss has no value_network attribute.")
        return cls(
            reward_offset,
            value_network,
            replay_buffer,
            gamma=gamma,
            loss_module=loss_module,
            **kwargs,
        )

    @classmethod
    def paper(
        cls,
        loss_module: Any,
        replay_buffer: Any,
        reward_offset: RewardOffset | None = None,
        *,
        horizon: int,
        **overrides: Any,
    ) -> DualCOIN:
        """The paper's dual-COIN (Section 5), built from a TorchRL loss as :meth:`from_loss`.

        COIN iterations happen when the returns of recent episodes are stable (footnote 5:
        ``trigger="dispersion"``, :class:`~torchrl_coin.coin.DispersionTrigger`'s defaults);
        each adds ``b_dual`` (``bonus_rule="paper"``, with ``T = horizon``); the offset
        starts at ``eps_b`` (``initial_fraction=None``: no scaled start). Pair it with
        ``RewardOffset(terminal="plain")`` in the replay buffer for the paper's ``r - B``,
        and act greedily.

        Args:
            loss_module: the TorchRL loss (``DQNLoss``), with its value estimator made.
            replay_buffer: the replay buffer, with a :class:`~torchrl_coin.RewardOffset`
                among its transforms (or pass ``reward_offset``).
            reward_offset (RewardOffset, optional): the offset transform, if not the buffer's.

        Keyword Args:
            horizon (int): the horizon ``T`` of ``b_dual`` (the env's time limit).
            **overrides: other constructor arguments; they replace the preset's.

        Examples:
            >>> from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
            >>> from torchrl.modules import MLP, QValueActor
            >>> from torchrl.objectives import DQNLoss
            >>> from torchrl_coin import DualCOIN, RewardOffset
            >>> qnet = QValueActor(MLP(in_features=4, out_features=2, num_cells=[8]),
            ...                    in_keys=["observation"], spec=OneHot(2))
            >>> loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
            >>> loss.make_value_estimator(gamma=0.99)
            >>> rb = ReplayBuffer(storage=LazyTensorStorage(1000),
            ...                   transform=RewardOffset(terminal="plain"))
            >>> coin = DualCOIN.paper(loss, rb, horizon=500)
            >>> coin
            DualCOIN(offset=0.1000, iterations=0, trigger=DispersionTrigger, bonus_rule=DualBonus)
        """
        settings: dict[str, Any] = {
            "trigger": "dispersion",
            "bonus_rule": "paper",
            "horizon": horizon,
            "initial_fraction": None,
            "start_basis": None,
            "start_floor": None,
        }
        return cls.from_loss(loss_module, replay_buffer, reward_offset, **{**settings, **overrides})

    @classmethod
    def reference(
        cls,
        loss_module: Any,
        replay_buffer: Any,
        reward_offset: RewardOffset | None = None,
        **overrides: Any,
    ) -> DualCOIN:
        """The authors' reference code's effective behaviour, built as :meth:`from_loss`.

        At most one COIN iteration (``trigger="one-shot"``: the dispersion trigger, once),
        of the reference code's bonus ``0.1 * (max Q - min Q) * (1 - gamma) + eps_b``
        (``bonus_rule="reference"``), from an offset that starts at ``eps_b``
        (``initial_fraction=None``, ``start_basis=None``, ``start_floor=None``;
        ``scale_basis="reward"``). The reference code shifts every reward alike
        (``RewardOffset(terminal="plain")``), acts greedily and regresses every action
        (:class:`~torchrl_coin.objectives.AllActionDQNLoss`); ``docs/reference_code.rst``
        says what differs.

        Args:
            loss_module: the TorchRL loss, with its value estimator made.
            replay_buffer: the replay buffer, with a :class:`~torchrl_coin.RewardOffset`
                among its transforms (or pass ``reward_offset``).
            reward_offset (RewardOffset, optional): the offset transform, if not the buffer's.

        Keyword Args:
            **overrides: other constructor arguments; they replace the preset's.

        Examples:
            >>> from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
            >>> from torchrl.modules import MLP, QValueActor
            >>> from torchrl.objectives import DQNLoss
            >>> from torchrl_coin import DualCOIN, RewardOffset
            >>> qnet = QValueActor(MLP(in_features=4, out_features=2, num_cells=[8]),
            ...                    in_keys=["observation"], spec=OneHot(2))
            >>> loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
            >>> loss.make_value_estimator(gamma=0.99)
            >>> rb = ReplayBuffer(storage=LazyTensorStorage(1000),
            ...                   transform=RewardOffset(terminal="plain"))
            >>> DualCOIN.reference(loss, rb)
            DualCOIN(offset=0.1000, iterations=0, trigger=OneShotTrigger, bonus_rule=ReferenceBonus)
        """
        settings: dict[str, Any] = {
            "trigger": "one-shot",
            "bonus_rule": "reference",
            "initial_fraction": None,
            "scale_basis": "reward",
            "start_basis": None,
            "start_floor": None,
        }
        return cls.from_loss(loss_module, replay_buffer, reward_offset, **{**settings, **overrides})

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

    # ------------------------------------------------------------- iteration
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

    def _initialise(self) -> float | None:
        """Sets the scaled start offset once learning has begun (see
        :meth:`RewardScale.start_offset`). Returns the offset set, or ``None`` (not yet,
        or nothing to scale it by: the initial offset stays)."""
        if self.updates == 0:
            return None
        ready, b0 = self.scale.start_offset(
            self.gamma, self.initial_fraction, self.start_basis, self.scale_basis
        )
        self.initialised = ready
        if b0 is None:  # nothing to scale by: the initial offset is the start ...
            if not ready:
                return None
            if self.start_floor is None or self.offset >= self.start_floor:
                self.scale.start_offset_value = self.offset
                return None
            b0 = self.offset  # ... raised to the floor
        if self.start_floor is not None:
            b0 = max(b0, self.start_floor)
        limit = self.offset_limit
        if limit is not None:
            b0 = min(b0, limit)
        self.target.set(b0)
        self.scale.start_offset_value = float(b0)
        return b0

    def step(self) -> float | None:
        """Performs a COIN iteration if the trigger fires; returns the bonus added or ``None``.

        With a :class:`~torchrl_coin.coin.OffsetGuard`, the bonus is cut so that
        the offset stays within :attr:`offset_limit`; at the limit no iteration happens.
        """
        if not self.initialised:
            self._initialise()
            return None
        self.reward_offset.mark_charge_base()  # iterations may begin from this offset
        if self.trigger.uses_convergence:
            self._measure_convergence()
        limit = self.offset_limit
        if limit is not None and self.offset >= limit:
            return None
        before = self.offset
        bonus = self.coin.step(self.q_values, self.value_scale)
        if bonus is None:
            return None
        if limit is not None and self.offset > limit:
            self.target.set(limit)
            bonus = limit - before
            self.coin.last_bonus = bonus
        self.trigger.observe_bonus(self._iteration_drop(before, bonus))
        self.history.append((self.frames, bonus, self.offset))
        self._mark_optimism(bonus)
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
