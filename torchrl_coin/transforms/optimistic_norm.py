"""The "Optimistic (norm.)" baseline of the COIN paper as a TorchRL ``Transform``.

Machado, Srinivasan and Bowling (2015), *Domain-Independent Optimistic
Initialization for Reinforcement Learning*, make zero-initialised values
optimistic without knowing the reward scale: rewards are divided by the
magnitude of the first non-zero reward the agent sees, and shifted by
``gamma - 1``::

    r' = r / |r_first| + (gamma - 1)

The shift lowers every discounted value by exactly 1 (``(gamma - 1) / (1 - gamma)``
in an infinite horizon), so a value estimate of 0 sits one normalised reward unit
above what it will learn: the same effect as initialising the values at ``+1`` in
the normalised scale, with a network that starts near 0. This is the form we
implement (source: the paper named above, as cited by the COIN paper's [42]);
the greedy policy of converged values is unchanged in an infinite horizon, as with
any constant shift.

Until the first non-zero reward arrives the scale is 1 (every reward so far was
0, so the scale does not matter for them); after that it stays fixed.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec, Unbounded  # type: ignore[import-untyped]
from torchrl.envs.transforms import Transform  # type: ignore[import-untyped]

from torchrl_coin.transforms._keys import (
    step_key,
    transform_reward_spec,
    transition_key,
)

__all__ = ["OptimisticRewardNormalization"]


class OptimisticRewardNormalization(Transform):
    """``r' = r / |r_first| + (gamma - 1)``, with ``r_first`` the first non-zero reward seen.

    Works in an env pipeline (``TransformedEnv``: the scale is fixed by the first
    non-zero reward that passes through) and in a replay buffer
    (``ReplayBuffer(transform=...)``, at sample time, storage untouched): there the
    training loop calls :meth:`observe` on each collected batch, so "first" means
    first in collection order, not in sampling order. The transform has no inverse:
    ``ReplayBuffer.extend`` stores the raw rewards.

    The reward spec becomes :class:`~torchrl.data.Unbounded` (same shape and
    device, a floating dtype), whatever it was: a ``Bounded`` spec's bounds
    ``[low, high]`` would map to ``[low / s + gamma - 1, high / s + gamma - 1]``,
    but the scale ``s = |r_first|`` is only known after the first non-zero reward,
    later than the env builds (and caches) its specs, and it can be any positive
    number up to ``max(|low|, |high|)``, arbitrarily close to 0; no finite bounds
    hold for every ``s``.

    Args:
        gamma (float): discount factor in ``[0, 1)``; the shift is ``gamma - 1``.

    Keyword Args:
        in_keys (sequence of NestedKey, optional): reward keys, as seen inside an env
            step. Defaults to ``["reward"]``. In a replay buffer the same keys are read
            under ``"next"``; keys that already start with ``"next"`` are used as given.
        out_keys (sequence of NestedKey, optional): where to write. Defaults to
            ``in_keys`` (in place). A new key is registered in the reward spec.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> norm = OptimisticRewardNormalization(gamma=0.9)
        >>> norm.observe(torch.tensor([0.0, -2.0, 5.0]))   # the first non-zero is -2
        >>> norm.scale
        tensor(2.)
        >>> batch = TensorDict({"next": {"reward": torch.tensor([[4.0], [0.0]])}}, [2])
        >>> norm(batch)["next", "reward"].squeeze(-1)
        tensor([ 1.9000, -0.1000])
        >>> from torchrl.data import Bounded
        >>> norm.transform_reward_spec(Bounded(-1.0, 1.0, shape=(1,)))
        UnboundedContinuous(
            shape=torch.Size([1]),
            space=ContinuousBox(
                low=Tensor(shape=torch.Size([1]), device=cpu, dtype=torch.float32, contiguous=True),
                high=Tensor(shape=torch.Size([1]), device=cpu, dtype=torch.float32, contiguous=True)),
            device=cpu,
            dtype=torch.float32,
            domain=continuous)
    """

    def __init__(
        self,
        gamma: float,
        *,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 <= gamma < 1:
            raise ValueError(
                f"OptimisticRewardNormalization: gamma must be a number in [0, 1), got {gamma!r}."
            )
        in_keys = ["reward"] if in_keys is None else list(in_keys)
        out_keys = list(in_keys) if out_keys is None else list(out_keys)
        if len(out_keys) != len(in_keys):
            raise ValueError(
                "OptimisticRewardNormalization: out_keys must have one key per in_key, "
                f"got {len(out_keys)} for {len(in_keys)}."
            )
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.gamma = float(gamma)
        self.register_buffer("scale", torch.tensor(1.0))
        self.register_buffer("seen", torch.tensor(False))

    # ------------------------------------------------------------ the map
    @torch.no_grad()
    def observe(self, reward: torch.Tensor | TensorDictBase) -> None:
        """Fixes the scale from the first non-zero reward in ``reward`` (collection order).

        ``reward`` is a reward tensor or a collected batch (read at
        ``("next", in_key)``). Non-finite rewards raise ``ValueError`` and leave the
        scale as it was.
        """
        if bool(self.seen):
            return
        if isinstance(reward, TensorDictBase):
            reward = reward.get(transition_key(self.in_keys[0]))
        flat = torch.as_tensor(reward).reshape(-1)
        if not bool(torch.isfinite(flat).all()):
            raise ValueError(
                "OptimisticRewardNormalization.observe: non-finite reward "
                f"{flat[~torch.isfinite(flat)][0].item()!r}; fix the environment's reward."
            )
        nonzero = flat.nonzero()
        if nonzero.numel():
            self.scale.copy_(flat[nonzero[0, 0]].abs().to(self.scale.dtype))
            self.seen.fill_(True)

    def normalize(self, reward: torch.Tensor) -> torch.Tensor:
        """``reward / scale + (gamma - 1)`` with the current scale (a new tensor)."""
        return reward / self.scale.to(reward.dtype) + (self.gamma - 1.0)

    def _apply_transform(self, reward: torch.Tensor) -> torch.Tensor:
        return self.normalize(reward)

    # ------------------------------------------------------------ env path
    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key in self.in_keys:
            reward = next_tensordict.get(step_key(in_key), None)
            if reward is not None:
                self.observe(reward)
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            reward = next_tensordict.get(step_key(in_key), None)
            if reward is None:
                if self.missing_tolerance:
                    continue
                raise KeyError(
                    f"OptimisticRewardNormalization: reward key {step_key(in_key)!r} not found "
                    f"in the step's 'next' tensordict (keys: "
                    f"{list(next_tensordict.keys(True, True))}); pass in_keys=[<your reward key>]."
                )
            next_tensordict.set(step_key(out_key), self._apply_transform(reward))
        return next_tensordict

    # ------------------------------------------------------------ replay-buffer path
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Normalises the rewards of a batch of transitions (read at ``("next", in_key)``).

        What ``ReplayBuffer.sample`` calls: the sampled batch is changed, the storage
        is not. The scale is not updated here (call :meth:`observe` on collected data).
        """
        for in_key, out_key in zip(self.in_keys, self.out_keys):
            rkey = transition_key(in_key)
            reward = tensordict.get(rkey, None)
            if reward is None:
                raise KeyError(
                    f"OptimisticRewardNormalization: reward key {rkey!r} not found in the "
                    f"batch (keys: {list(tensordict.keys(True, True))}); pass "
                    "in_keys=[<your reward key>]."
                )
            tensordict.set(transition_key(out_key), self._apply_transform(reward))
        return tensordict

    # ------------------------------------------------------------ specs
    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        """An unbounded float spec of the same shape and device, for a leaf or each ``in_key``.

        See the class docstring for why bounds cannot be carried over. With
        ``out_keys != in_keys`` the new key is added to the reward spec and the raw
        reward keeps its spec.
        """
        return transform_reward_spec(
            type(self).__name__,
            reward_spec,
            self.in_keys,
            self.out_keys,
            self._unbounded,
            missing_ok=self.missing_tolerance,
        )

    @staticmethod
    def _unbounded(spec: TensorSpec) -> TensorSpec:
        dtype = spec.dtype if spec.dtype.is_floating_point else torch.get_default_dtype()
        return Unbounded(shape=spec.shape, device=spec.device, dtype=dtype)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(gamma={self.gamma}, scale={self.scale.item():.4g}, "
            f"seen={bool(self.seen)})"
        )
