"""A reward transform that subtracts a (changing) offset: the target of dual-COIN."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import torch
from tensordict import TensorDictBase, is_tensor_collection
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec  # type: ignore[import-untyped]
from torchrl.envs.transforms import Transform  # type: ignore[import-untyped]

from torchrl_coin._compat import replace_entry
from torchrl_coin.transforms._keys import shifted_leaf_spec, transform_reward_spec
from torchrl_coin.transforms._options import (
    ABSORBING_CLOCKS,
    PUBLIC_TERMINAL_MODES,
    TERMINAL_MODES,
    check_offset_options,
    init_signature,
    refuse_other_class_options,
)
from torchrl_coin.transforms._shift import (
    ShiftConstants,
    discount_k,
    refuse_unvalued_terminals,
    terminal_flags,
)
from torchrl_coin.transforms._step_cap import CAP_STATISTICS, StepRewardCap
from torchrl_coin.transforms._transitions import (
    TransitionKeys,
    plain_transition,
    read_transitions,
    sits_in_env,
)

__all__ = ["ABSORBING_CLOCKS", "CAP_STATISTICS", "TERMINAL_MODES", "RewardOffset"]


class RewardOffset(StepRewardCap, Transform):
    r"""Subtracts an offset ``B`` from the reward.

    The reward becomes ``r - B`` (the paper's dual-COIN reward). What a *terminal*
    transition is worth is the ``terminal`` option. An episode that ends is treated
    as entering an absorbing state that keeps receiving ``-B``, whose value ``V_T`` the
    terminal transition bootstraps from: ``r' = r - B + terminated * gamma * V_T``.

    * ``"capped"`` (default): ``V_T = -min(B, c) / (1 - gamma)`` with ``c`` the median
      (``cap="median"``, default) or the largest (``cap="largest"``) non-terminal reward
      seen, at least 0 (:attr:`step_reward_cap`): the closed form where the offset is
      within what a typical step of the task pays (dense rewards), the plain offset where
      no step pays (sparse goals, per-step costs). ``ending_floor=True`` (default) charges
      the absorbing state at least the largest terminal reward seen, at most the closed
      form, so that a greedy agent does not stop at the first goal it finds.
    * ``"closed-form"``: ``V_T = -B / (1 - gamma)``, the converged absorbing value, so
      that every converged Q-value shifts by exactly ``B / (1 - gamma)`` and the greedy
      policy is unchanged (Lemma 2 carried to episodic tasks). While values are still
      learned it makes terminal transitions look worse than anything else.
    * ``"plain"``: ``V_T = 0``, the paper's ``r - B``; with a constant offset, the reward
      shift baseline. Ending an episode early pays once ``B`` exceeds the rewards.

    What each mode does to learning and where it fails are in the docs' page "The reward
    offset, replay buffers and terminal states"; a learned absorbing value is
    :class:`torchrl_coin.experimental.AbsorbingRewardOffset`. Truncation (a time limit)
    is not termination and gets no terminal value.

    The terminal value needs the loss's discount ``gamma``, and only on terminal
    transitions: :class:`~torchrl_coin.DualCOIN` (:meth:`~torchrl_coin.DualCOIN.from_loss`)
    sets it where it is ``None``; a terminal transition shifted before that raises.

    The same object works in two places:

    * inside a :class:`~torchrl.envs.TransformedEnv`, per step: it reads
      ``"reward"`` (and ``"terminated"``) of the step's ``"next"`` tensordict and
      shifts the reward spec (a :class:`~torchrl.data.Bounded` spec gets shifted
      bounds, computed with the offset in force when the spec is built);
    * inside ``ReplayBuffer(transform=...)`` (or a ``Compose`` there), at sample time:
      it reads the transition's ``("next", "reward")`` and ``("next", "terminated")``.
      The storage keeps the raw rewards, so raising the offset acts on every stored
      transition at once, with no rewrite of the buffer.

    Sampling is a read: :meth:`forward` and :meth:`shift` are pure functions of the raw
    rewards and the transform's state. What ``terminal="capped"`` learns from the task
    (the cap ``c``, the largest ending reward) is gathered where data is *written*: in a
    replay buffer on ``extend`` / ``add`` (TorchRL calls a buffer transform's inverse
    there; the data is stored unchanged), in an env on each step
    (:meth:`observe_rewards`). So ``cap="median"`` is the median of the first 10,000
    non-terminal rewards written, whatever the sampler draws and however often.

    The offset is the 0-d float buffer :attr:`offset`: it is in ``state_dict()``,
    follows ``.to(device)`` and is changed in place (``offset.add_(b)``).

    Args:
        offset (float or torch.Tensor, optional): the starting offset ``B``. Defaults to ``0.0``.

    Keyword Args:
        terminal (str, optional): ``"capped"``, ``"closed-form"`` or ``"plain"`` (see
            above). Defaults to ``"capped"``.
        gamma (float, optional): discount factor of the loss, in ``[0, 1)``: the terminal
            value of every mode but ``"plain"`` and n-step rewards need it. Defaults to
            ``None`` (set by :class:`~torchrl_coin.DualCOIN`).
        cap (str, optional): ``terminal="capped"``'s per-step reward ``c``: the median of
            the first 10,000 non-terminal rewards (``"median"``) or the largest seen
            (``"largest"``). Defaults to ``"median"``.
        ending_floor (bool, optional): ``terminal="capped"`` only: the absorbing state's
            charge is at least the largest terminal reward seen (see above). Defaults to
            ``True`` with ``terminal="capped"``.
        in_keys (sequence of NestedKey, optional): reward keys, as seen inside an env step.
            Defaults to ``["reward"]``. In a replay buffer the same keys are read under
            ``"next"``; keys that already start with ``"next"`` are used as given.
        out_keys (sequence of NestedKey, optional): where the shifted reward is written.
            Defaults to ``in_keys`` (in place).
        terminated_key (NestedKey, optional): terminal flag, as seen inside an env step.
            Defaults to ``"terminated"``.
        steps_key (NestedKey, optional): where a replay-buffer batch says how many real
            steps an n-step reward sums (TorchRL's ``MultiStepTransform`` writes
            ``"steps_to_next_obs"``, the default). When present, the offset of a
            ``k``-step transition is ``B (1 - gamma^k) / (1 - gamma)``; needs ``gamma``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_coin import RewardOffset
        >>> batch = TensorDict(
        ...     {"next": {"reward": torch.ones(3, 1),
        ...               "terminated": torch.tensor([[False], [True], [False]])}},
        ...     batch_size=[3],
        ... )
        >>> shift = RewardOffset(0.5, terminal="plain")  # the reward-shift baseline
        >>> shift(batch.clone())["next", "reward"].squeeze(-1)
        tensor([0.5000, 0.5000, 0.5000])
        >>> t = RewardOffset(0.5, terminal="closed-form", gamma=0.9)
        >>> t(batch.clone())["next", "reward"].squeeze(-1)  # 1 - 0.5 - 0.9 * 0.5 / 0.1
        tensor([ 0.5000, -4.0000,  0.5000])
        >>> t.offset.add_(0.5)
        tensor(1.)
        >>> t.state_dict()["offset"]
        tensor(1.)
        >>> RewardOffset()  # the recommended terminal value; DualCOIN sets gamma
        RewardOffset(offset=0.0000, terminal='capped', gamma=None, cap='median', ending_floor=True, keys=['reward'])
    """

    #: the terminal modes this class offers
    terminal_modes: tuple[str, ...] = PUBLIC_TERMINAL_MODES

    def __new__(cls, *args: Any, **kwargs: Any) -> RewardOffset:
        refuse_other_class_options(cls is RewardOffset, kwargs)
        return super().__new__(cls)

    def __init__(
        self,
        offset: float | torch.Tensor = 0.0,
        *,
        terminal: str = "capped",
        gamma: float | None = None,
        cap: str | None = None,
        ending_floor: bool | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        terminated_key: NestedKey = "terminated",
        steps_key: NestedKey = "steps_to_next_obs",
    ) -> None:
        self._build(
            offset,
            terminal=terminal,
            gamma=gamma,
            cap=cap,
            ending_floor=ending_floor,
            in_keys=in_keys,
            out_keys=out_keys,
            terminated_key=terminated_key,
            steps_key=steps_key,
        )

    def _build(
        self,
        offset: float | torch.Tensor,
        *,
        terminal: str,
        gamma: float | None,
        cap: str | None,
        ending_floor: bool | None,
        in_keys: Sequence[NestedKey] | None,
        out_keys: Sequence[NestedKey] | None,
        terminated_key: NestedKey,
        steps_key: NestedKey,
        absorbing_tau: float = 0.005,
        absorbing_clock: str = "updates",
        iteration_charge: bool = False,
    ) -> None:
        offset_value = float(offset.item() if isinstance(offset, torch.Tensor) else offset)
        cap, tau = check_offset_options(
            offset_value,
            terminal=terminal,
            modes=type(self).terminal_modes,
            gamma=gamma,
            absorbing_tau=absorbing_tau,
            absorbing_clock=absorbing_clock,
            cap=cap,
            ending_floor=ending_floor,
            iteration_charge=iteration_charge,
        )
        if ending_floor is None:
            ending_floor = terminal == "capped"
        if in_keys is None:
            in_keys = ["reward"]
        if out_keys is None:
            out_keys = list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        # the constants a shift reads, on the device and in the dtype last asked
        self._shift_constants = ShiftConstants()
        self.terminal = terminal
        self.gamma = gamma
        self.absorbing_tau = tau
        self.absorbing_clock = absorbing_clock
        self.terminated_key = terminated_key
        self.steps_key = steps_key
        self.register_buffer("offset", torch.tensor(offset_value, dtype=torch.float32))
        # the learned value of the absorbing state (terminal="absorbing"); starts where an
        # untrained network's values start
        self.register_buffer("absorbing_value", torch.tensor(0.0, dtype=torch.float32))
        self._init_cap(cap, ending_floor, iteration_charge)

    @property
    def gamma(self) -> float | None:
        """The loss's discount factor (``None``: not set yet; :class:`~torchrl_coin.DualCOIN`
        sets it)."""
        return self._gamma

    @gamma.setter
    def gamma(self, value: float | None) -> None:
        if value is not None:
            value = float(value)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"RewardOffset: gamma must be in [0, 1), got {value!r}.")
        self._gamma = value
        self._shift_constants.clear()  # the terminal value depends on it

    # ------------------------------------------------------------------ math
    @property
    def terminal_correction(self) -> bool:
        """Whether terminal transitions get a value for the absorbing state (any mode but plain)."""
        return self.terminal != "plain"

    @property
    def terminal_factor(self) -> float:
        """Extra multiple of the offset paid on a terminal transition in the closed form:
        ``gamma / (1 - gamma)`` (``0`` in the other modes, and while ``gamma`` is unset)."""
        if self.terminal != "closed-form" or self.gamma is None:
            return 0.0
        return self.gamma / (1.0 - self.gamma)

    def terminal_value(self) -> torch.Tensor:
        """The value a terminal transition bootstraps from (0-d tensor): ``0`` (plain),
        ``-B / (1 - gamma)`` (closed form), the learned :attr:`absorbing_value` or
        ``-min(B, c) / (1 - gamma)`` (capped, ``c`` the :attr:`step_reward_cap`)."""
        if self.terminal == "absorbing":
            return self.absorbing_value
        if self.terminal != "plain" and self.gamma is None:
            raise ValueError(
                f"RewardOffset(terminal={self.terminal!r}): the terminal value needs the "
                "loss's discount factor; pass gamma=<the loss's gamma>."
            )
        if self.terminal == "capped":
            return -self.capped_charge(self.offset)
        if self.terminal == "closed-form":
            return -self.offset / (1.0 - cast(float, self.gamma))
        return torch.zeros_like(self.offset)

    def shift(
        self,
        reward: torch.Tensor,
        terminated: torch.Tensor | None = None,
        steps: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Returns the shifted reward for raw ``reward`` (and ``terminated`` flags).

        ``terminated`` is required unless ``terminal="plain"``: a terminal transition
        adds ``gamma^k * V_T`` with ``V_T`` the :meth:`terminal_value`. ``steps`` (the
        number ``k`` of real steps summed in an n-step reward, TorchRL's
        ``"steps_to_next_obs"``) switches to the n-step shift
        ``B (1 - gamma^k) / (1 - gamma)``, which equals the 1-step shifted rewards
        summed with discount over the ``k`` steps.

        A pure function of the rewards and the transform's state: it changes no buffer
        (the statistics of ``terminal="capped"`` are gathered where data is written,
        :meth:`observe_rewards`). It runs on ``reward``'s device, with no host read.
        """
        offset, v_abs, bootstrap, zero = self._shift_constants.get(
            self, reward.device, reward.dtype
        )
        if steps is None:
            terminal = self.terminal
            if terminal == "plain":
                return reward - offset
            terminated = terminal_flags(reward, terminated, self.terminal, self.terminated_key)
            if self._gamma is None:  # no terminal value yet: refused on terminal transitions
                refuse_unvalued_terminals(terminated, terminal)
                return reward - offset
            if terminal == "closed-form":  # r - B - terminated * gamma B / (1 - gamma)
                return reward - torch.where(
                    terminated, offset + offset * self.terminal_factor, offset
                )
            if terminal == "capped":  # r - B + terminated * gamma V_T (finite for a finite B)
                return (reward - offset).addcmul_(terminated, bootstrap)
            # the learned value: a non-finite V_T stays on the terminal transitions
            return (reward - offset).add_(torch.where(terminated, bootstrap, zero))
        gamma = cast(float, self.gamma)
        gk = discount_k(reward, steps, self.gamma)
        base = offset * (1 - gk) / (1 - gamma)
        if self.terminal == "plain":
            return reward - base
        terminated = terminal_flags(reward, terminated, self.terminal, self.terminated_key)
        if self.terminal == "closed-form":  # r - B - terminated * gamma^k B / (1 - gamma)
            return reward - torch.where(terminated, base + offset * gk / (1 - gamma), base)
        return reward - base + torch.where(terminated, gk * v_abs, torch.zeros_like(reward))

    def _constants(self, device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
        """The offset ``B`` and the terminal value ``V_T`` on ``device`` in ``dtype``
        (:class:`~torchrl_coin.transforms._shift.ShiftConstants`: kept until the state
        changes)."""
        return self._shift_constants.get(self, device, dtype)

    def _load_from_state_dict(
        self,
        state_dict: dict[str, Any],
        prefix: str,
        local_metadata: dict[str, Any],
        strict: bool,
        missing_keys: list[str],
        unexpected_keys: list[str],
        error_msgs: list[str],
    ) -> None:
        # a state dict written before the learned values existed: they start where a
        # fresh transform starts (0), as the run that wrote it had them
        state_dict.setdefault(prefix + "absorbing_value", torch.zeros_like(self.absorbing_value))
        self._fill_missing_cap_state(state_dict, prefix)
        super()._load_from_state_dict(
            state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
        )

    # ---------------------------------------------------------- env path
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        terminated = (
            next_tensordict.get(self.terminated_key, None) if self.terminal_correction else None
        )
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            reward = next_tensordict.get(in_key, None)
            if reward is None:
                if self.missing_tolerance:
                    continue
                raise KeyError(
                    f"RewardOffset: reward key {in_key!r} not found in the step's 'next' "
                    f"tensordict (keys: {list(next_tensordict.keys(True, True))}); pass "
                    "in_keys=[<your reward key>]."
                )
            # an env step is where the env path writes: the statistics see it first
            self.observe_rewards(reward, terminated)
            next_tensordict.set(out_key, self.shift(reward, terminated))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return tensordict_reset

    # ------------------------------------------------- replay-buffer path
    def _transition_keys(self) -> TransitionKeys:
        """The transform's keys as a stored transition holds them (made again when the
        transform's keys change)."""
        state = self.__dict__
        keys = state.get("_transition_keys_made")
        # the keys as Transform's in_keys / out_keys properties read them, without their calls
        settings = (
            self.terminated_key,
            self.steps_key,
            state.get("_in_keys") or [],
            state.get("_out_keys") or [],
        )
        if keys is None or keys.settings != settings:
            keys = TransitionKeys(*settings)
            state["_transition_keys_made"] = keys
        return keys

    def _read_transitions(self, tensordict: TensorDictBase, where: str) -> tuple[Any, ...]:
        """:func:`~torchrl_coin.transforms._transitions.read_transitions` with this
        transform's keys and terminal mode."""
        terminal = self.terminal if self.terminal_correction else None
        return read_transitions(
            self._transition_keys(), tensordict, where, terminal=terminal, steps_key=self.steps_key
        )

    def _plain_transition(self, tensordict: Any) -> tuple[Any, ...] | None:
        """:func:`~torchrl_coin.transforms._transitions.plain_transition` with this
        transform's keys."""
        return plain_transition(self._transition_keys(), tensordict, self.terminal != "plain")

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Shifts the rewards of a batch of transitions (what ``ReplayBuffer.sample`` calls).

        Rewards are read at ``("next", *in_key)``; the terminal flag at
        ``("next", *terminated_key)``; n-step rewards are recognised by ``steps_key``
        (see :meth:`shift`). The sampled batch is changed; the storage and the
        transform's state are not (sampling is a read).
        """
        plain = self._plain_transition(tensordict)
        if plain is not None:  # one reward of a 1-step transition: the direct reads
            nxt, reward, terminated, out_key = plain
            # the shift of an entry of nxt: that entry's shape and device
            replace_entry(nxt, out_key, self.shift(reward, terminated), shaped_like_entries=True)
            return tensordict
        source, terminated, steps, rewards = self._read_transitions(tensordict, "sampled batch")
        for reward, okey in rewards:
            source.set(okey, self.shift(reward, terminated, steps))
        return tensordict

    def _forward_private(self, tensordict: TensorDictBase) -> TensorDictBase:
        """:meth:`forward` of a sampled batch that only the caller holds (a replay buffer's
        copy of the stored transitions, never a view of the storage): the common case,
        the 1-step rewards of ``terminal="capped"`` shifted in place in their own key,
        makes no new tensor (the values :meth:`shift` returns); any other case is
        :meth:`forward`."""
        if type(self).forward is not RewardOffset.forward:  # a subclass's own forward
            return self.forward(tensordict)
        keys = self._transition_keys()
        plain = plain_transition(keys, tensordict, True) if self.terminal == "capped" else None
        if plain is None or self._gamma is None:
            return self.forward(tensordict)
        _, reward, terminated, out_key = plain
        if (
            terminated is None  # not with reads_terminal=True: for the type checker
            or keys.plain is None  # never (the reads went through it): for the type checker
            or keys.plain[0] != out_key  # shifted into another key: the reward stays
            or terminated.dtype != torch.bool
            or terminated.shape != reward.shape
            or (not (terminated.is_cpu and reward.is_cpu) and terminated.device != reward.device)
            or not reward.is_floating_point()
            or reward.requires_grad
        ):
            return self.forward(tensordict)
        offset, _, bootstrap, _ = self._shift_constants.get(self, reward.device, reward.dtype)
        reward.sub_(offset).addcmul_(terminated, bootstrap)
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The replay buffer's write path (``extend`` / ``add`` call a transform's
        inverse): gathers the statistics of ``terminal="capped"`` from the transitions
        written (:meth:`_observe_written`) and returns them unchanged, so the storage keeps
        the raw rewards. Inside an env, where the step path gathers them, a no-op."""
        if not self._gathers or sits_in_env(self):
            return tensordict
        return self._observe_written(tensordict)

    def _observe_written(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Gathers the statistics of ``terminal="capped"`` from transitions written to a
        replay buffer (:meth:`observe_rewards` of their rewards and terminal flags) and
        returns them unchanged: the replay buffer's write path, which a buffer's
        ``Compose`` that knows it is one may call directly (the inverse,
        :meth:`_inv_call`, first asks whether the transform sits in an env)."""
        if self.terminal != "capped":
            return tensordict
        plain = self._plain_transition(tensordict)
        if plain is not None:
            _, reward, terminated, _ = plain
            if not self._observe_on_host(reward, terminated):
                self._observe_tensors(reward, terminated)
            return tensordict
        if not is_tensor_collection(tensordict):
            return tensordict
        _, terminated, steps, rewards = self._read_transitions(tensordict, "data written")
        for reward, _ in rewards:
            self.observe_rewards(reward, terminated, steps)
        return tensordict

    @property
    def _gathers(self) -> bool:
        """Whether the transform keeps statistics of the rewards written."""
        return self.terminal == "capped"

    def observe_rewards(
        self,
        reward: torch.Tensor,
        terminated: torch.Tensor | None = None,
        steps: torch.Tensor | None = None,
    ) -> None:
        """Gathers what ``terminal="capped"`` reads from written rewards: the cap ``c``
        (:attr:`step_reward_cap`, from finite non-terminal rewards; its median sample with
        ``cap="median"``) and, with ``ending_floor``, :attr:`ending_reward_max`. A no-op in
        the other modes.

        The replay buffer calls it when data is written (``extend`` / ``add``), an env
        step when a step is taken; sampling never does. Data on an accelerator takes
        masked tensor ops on its device: no host read, but for a handful per run that tell
        when the median sample has filled (after which writes no longer touch it). A CPU
        write of up to 128 rewards (a buffer written a few frames at a time) is read on the
        host, where that waits for nothing, and the median sample's median is kept there
        (the same values).

        Examples:
            >>> import torch
            >>> from torchrl_coin import RewardOffset
            >>> t = RewardOffset(0.5, terminal="capped", cap="median", gamma=0.9)
            >>> t.observe_rewards(torch.tensor([1.0, 3.0, 2.0, 9.0]),
            ...                   terminated=torch.tensor([False, False, False, True]))
            >>> t.step_reward_cap  # the median non-terminal reward; 9 ended an episode
            tensor(2.)
        """
        if not self._gathers:
            return
        # a small write on the CPU: host reads, outside autograd's context (nothing to record)
        if steps is None and self._observe_on_host(reward, terminated):
            return
        self._observe_tensors(reward, terminated, steps)

    # ------------------------------------------------------------- specs
    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        """Shifts a reward spec: a leaf spec, or the entries ``in_keys`` of a ``Composite``.

        A :class:`~torchrl.data.Bounded` spec gets bounds that cover every reward
        :meth:`shift` can return with the current offset ``B``: ``[low - B, high - B]``,
        widened on the side ``B`` points to by the terminal payment
        ``gamma * B / (1 - gamma)`` when ``terminal_correction=True`` (for ``B > 0``
        the low bound is ``low - B - gamma * B / (1 - gamma)``). An
        :class:`~torchrl.data.Unbounded` spec stays unbounded. With
        ``out_keys != in_keys`` the shifted spec is registered under the out key and
        the raw reward keeps its spec.

        The bounds use the offset in force when the spec is built, and
        :class:`~torchrl.envs.TransformedEnv` caches its specs: when the offset
        changes during training and the reward spec is ``Bounded``, build the env
        with ``TransformedEnv(env, t, cache_specs=False)`` so that the spec follows.
        """
        return transform_reward_spec(
            type(self).__name__,
            reward_spec,
            self.in_keys,
            self.out_keys,
            self._shift_spec,
            missing_ok=self.missing_tolerance,
        )

    def _shift_spec(self, spec: TensorSpec) -> TensorSpec:
        return shifted_leaf_spec(self, spec)

    def __repr__(self) -> str:
        extra = f", gamma={self.gamma}" if self.terminal_correction else ""
        if self.absorbing_tau != 0.005 and self.terminal == "absorbing":
            extra += f", absorbing_tau={self.absorbing_tau}"
        if self.absorbing_clock != "updates":
            extra += f", absorbing_clock={self.absorbing_clock!r}"
        if self.cap != "largest":
            extra += f", cap={self.cap!r}"
        if self.ending_floor:
            extra += ", ending_floor=True"
        if self.iteration_charge:
            extra += ", iteration_charge=True"
        return (
            f"{self.__class__.__name__}(offset={float(self.offset):.4f}, "
            f"terminal={self.terminal!r}{extra}, keys={self.in_keys})"
        )


RewardOffset.__signature__ = init_signature(RewardOffset)  # type: ignore[attr-defined]
