"""A reward transform that subtracts a (changing) offset: the target of dual-COIN."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from torchrl_coin.transforms._keys import _as_tuple, transform_reward_spec

__all__ = ["RewardOffset"]


class RewardOffset(Transform):
    r"""Subtracts an offset ``B`` from the reward.

    With ``terminal_correction=False`` the reward becomes ``r - B``. With
    ``terminal_correction=True`` a terminal transition also pays the value of an
    absorbing state that keeps receiving ``-B``:

    .. math::
        r' = r - B - \mathrm{terminated} \cdot \gamma B / (1 - \gamma)

    so that every Q-value shifts by exactly ``B / (1 - gamma)`` and the greedy
    policy of the converged values is unchanged (Lemma 2 of the COIN paper carried
    to episodic tasks). Truncation (a time limit) is not termination and gets no
    correction.

    The same object works in two places:

    * inside a :class:`~torchrl.envs.TransformedEnv`, per step: it reads
      ``"reward"`` (and ``"terminated"``) of the step's ``"next"`` tensordict and
      shifts the reward spec (a :class:`~torchrl.data.Bounded` spec gets shifted
      bounds, computed with the offset in force when the spec is built);
    * inside ``ReplayBuffer(transform=...)``, at sample time: it reads the
      transition's ``("next", "reward")`` and ``("next", "terminated")``. The
      storage keeps the raw rewards, so raising the offset acts on every stored
      transition at once, with no rewrite of the buffer.

    The offset is the 0-d float buffer :attr:`offset`: it is in ``state_dict()``,
    follows ``.to(device)`` and is changed in place (``offset.add_(b)``).

    Args:
        offset (float or torch.Tensor, optional): the starting offset ``B``. Defaults to ``0.0``.

    Keyword Args:
        terminal_correction (bool, optional): also subtract ``gamma * B / (1 - gamma)``
            on terminal transitions. Needs ``gamma``. Defaults to ``False``.
        gamma (float, optional): discount factor, in ``[0, 1)``. Required with
            ``terminal_correction=True``.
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
        >>> t = RewardOffset(0.5, terminal_correction=True, gamma=0.9)
        >>> batch = TensorDict(
        ...     {"next": {"reward": torch.ones(3, 1),
        ...               "terminated": torch.tensor([[False], [True], [False]])}},
        ...     batch_size=[3],
        ... )
        >>> t(batch)["next", "reward"].squeeze(-1)
        tensor([ 0.5000, -4.0000,  0.5000])
        >>> t.offset.add_(0.5)
        tensor(1.)
        >>> t.state_dict()["offset"]
        tensor(1.)
    """

    def __init__(
        self,
        offset: float | torch.Tensor = 0.0,
        *,
        terminal_correction: bool = False,
        gamma: float | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        terminated_key: NestedKey = "terminated",
        steps_key: NestedKey = "steps_to_next_obs",
    ) -> None:
        offset_value = float(offset.item() if isinstance(offset, torch.Tensor) else offset)
        if not math.isfinite(offset_value):
            raise ValueError(f"RewardOffset: offset must be a finite number, got {offset!r}.")
        if gamma is not None and not (0.0 <= float(gamma) < 1.0):
            raise ValueError(f"RewardOffset: gamma must be in [0, 1), got {gamma!r}.")
        if terminal_correction and gamma is None:
            raise ValueError(
                "RewardOffset: terminal_correction=True needs the discount factor; "
                "pass gamma=<your loss's gamma>."
            )
        if in_keys is None:
            in_keys = ["reward"]
        if out_keys is None:
            out_keys = list(in_keys)
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.terminal_correction = bool(terminal_correction)
        self.gamma = None if gamma is None else float(gamma)
        self.terminated_key = terminated_key
        self.steps_key = steps_key
        self.register_buffer("offset", torch.tensor(offset_value, dtype=torch.float32))

    # ------------------------------------------------------------------ math
    @property
    def terminal_factor(self) -> float:
        """Extra multiple of the offset paid on a terminal transition: ``gamma / (1 - gamma)``."""
        if not self.terminal_correction:
            return 0.0
        return self.gamma / (1.0 - self.gamma)

    def shift(
        self,
        reward: torch.Tensor,
        terminated: torch.Tensor | None = None,
        steps: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Returns the shifted reward for raw ``reward`` (and ``terminated`` flags).

        ``terminated`` is required when ``terminal_correction=True``. ``steps`` (the
        number ``k`` of real steps summed in an n-step reward, TorchRL's
        ``"steps_to_next_obs"``) switches to the n-step shift
        ``B (1 - gamma^k) / (1 - gamma)`` (plus ``gamma^k B / (1 - gamma)`` on terminal
        transitions with the correction), which equals the 1-step shifted rewards
        summed with discount over the ``k`` steps.
        """
        offset = self.offset
        if offset.device != reward.device or offset.dtype != reward.dtype:
            offset = offset.to(device=reward.device, dtype=reward.dtype)
        if steps is None:
            base, terminal = offset, offset * self.terminal_factor
        else:
            if self.gamma is None:
                raise ValueError(
                    "RewardOffset: the batch holds n-step rewards ('steps_to_next_obs' is set, "
                    "e.g. by MultiStepTransform); pass gamma=<the loss's gamma> so that the "
                    "offset of a k-step reward is B (1 - gamma^k) / (1 - gamma)."
                )
            gk = torch.full_like(reward, self.gamma) ** steps.reshape(reward.shape).to(reward.dtype)
            base = offset * (1 - gk) / (1 - self.gamma)
            terminal = offset * gk / (1 - self.gamma)
        if not self.terminal_correction:
            return reward - base
        if terminated is None:
            raise KeyError(
                "RewardOffset(terminal_correction=True) needs the terminal flag "
                f"{self.terminated_key!r} next to the reward; it is missing."
            )
        if terminated.shape != reward.shape:
            terminated = terminated.reshape(reward.shape)
        if terminated.dtype != torch.bool:
            terminated = terminated.bool()
        return reward - torch.where(terminated, base + terminal, base)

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
            next_tensordict.set(out_key, self.shift(reward, terminated))
        return next_tensordict

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return tensordict_reset

    # ------------------------------------------------- replay-buffer path
    def _transition_key(self, key: NestedKey) -> tuple[str, ...]:
        key = _as_tuple(key)
        return key if key[0] == "next" else ("next", *key)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Shifts the rewards of a batch of transitions (what ``ReplayBuffer.sample`` calls).

        Rewards are read at ``("next", *in_key)``; the terminal flag at
        ``("next", *terminated_key)``; n-step rewards are recognised by ``steps_key``
        (see :meth:`shift`). The sampled batch is changed, the storage is not.
        """
        nxt = tensordict.get("next", None)

        def read(key: tuple[str, ...]) -> torch.Tensor | None:
            if nxt is None:
                return tensordict.get(key, None)
            return nxt.get(key[1] if len(key) == 2 else key[1:], None)

        terminated = None
        if self.terminal_correction:
            tkey = self._transition_key(self.terminated_key)
            terminated = read(tkey)
            if terminated is None:
                raise KeyError(
                    f"RewardOffset(terminal_correction=True): terminal flag {tkey!r} not found "
                    "in the sampled batch; store it in the replay buffer or pass "
                    "terminated_key=<your key>."
                )
        steps = tensordict.get(self.steps_key, None)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            rkey, okey = self._transition_key(in_key), self._transition_key(out_key)
            reward = read(rkey)
            if reward is None:
                raise KeyError(
                    f"RewardOffset: reward key {rkey!r} not found in the sampled batch "
                    f"(keys: {list(tensordict.keys(True, True))}); pass in_keys=[<your reward key>]."
                )
            shifted = self.shift(reward, terminated, steps)
            if nxt is not None:
                nxt.set(okey[1] if len(okey) == 2 else okey[1:], shifted)
            else:
                tensordict.set(okey, shifted)
        return tensordict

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
        if isinstance(spec, Unbounded):
            return spec.clone()
        if isinstance(spec, Bounded):
            b = float(self.offset)
            low = spec.space.low - b - (b * self.terminal_factor if b > 0 else 0.0)
            high = spec.space.high - b - (b * self.terminal_factor if b < 0 else 0.0)
            return Bounded(
                low=low, high=high, shape=spec.shape, dtype=spec.dtype, device=spec.device
            )
        raise ValueError(
            f"RewardOffset: reward spec of type {type(spec).__name__} cannot be shifted; "
            "use an Unbounded or Bounded float reward spec."
        )

    def __repr__(self) -> str:
        extra = f", gamma={self.gamma}" if self.terminal_correction else ""
        return (
            f"{self.__class__.__name__}(offset={float(self.offset):.4f}, "
            f"terminal_correction={self.terminal_correction}{extra}, keys={self.in_keys})"
        )
