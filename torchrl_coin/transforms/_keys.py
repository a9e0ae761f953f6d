"""Key and reward-spec helpers shared by the reward transforms of torchrl-coin.

A reward transform sees its keys in two layouts: inside an env step it reads
``"reward"`` from the step's ``"next"`` tensordict, in a replay buffer it reads
``("next", "reward")`` from a transition. Users may write either form; these
helpers map one to the other, and shift a reward spec's bounds by the offset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, cast

from tensordict.utils import NestedKey, unravel_key
from torchrl.data import (  # type: ignore[import-untyped]
    Bounded,
    Composite,
    TensorSpec,
    Unbounded,
)

if TYPE_CHECKING:
    from torchrl_coin.transforms.reward_offset import RewardOffset

__all__: list[str] = []


def _as_tuple(key: NestedKey) -> tuple[str, ...]:
    return (key,) if isinstance(key, str) else cast(tuple[str, ...], tuple(key))


def step_key(key: NestedKey) -> NestedKey:
    """``key`` as seen inside an env step: a leading ``"next"`` is dropped."""
    key = _as_tuple(key)
    if len(key) > 1 and key[0] == "next":
        key = key[1:]
    return unravel_key(key)


def transition_key(key: NestedKey) -> tuple[str, ...]:
    """``key`` as stored in a transition: under ``"next"`` unless it already is."""
    key = _as_tuple(key)
    return key if key[0] == "next" else ("next", *key)


def transform_reward_spec(
    owner: str,
    reward_spec: TensorSpec,
    in_keys: Sequence[NestedKey],
    out_keys: Sequence[NestedKey],
    leaf_fn: Callable[[TensorSpec], TensorSpec],
    *,
    missing_ok: bool = False,
) -> TensorSpec:
    """Applies ``leaf_fn`` to a leaf reward spec, or to each ``in_key`` of a ``Composite``.

    In a ``Composite`` the result goes to the matching ``out_key`` (a new entry
    when ``out_key != in_key``, so TorchRL's "unaccounted for" check passes and
    the new key appears in rollouts); the ``in_key`` entry is kept as it is, as
    the raw reward stays in the data. Keys starting with ``"next"`` are read
    without it (the reward spec describes the step's ``"next"`` tensordict).
    A missing ``in_key`` raises ``KeyError`` unless ``missing_ok``.
    """
    if not isinstance(reward_spec, Composite):
        return leaf_fn(reward_spec)
    present = set(reward_spec.keys(True, True))
    for in_key, out_key in zip(in_keys, out_keys):
        in_key, out_key = step_key(in_key), step_key(out_key)
        if in_key not in present:
            if missing_ok:
                continue
            raise KeyError(
                f"{owner}: reward key {in_key!r} is not in the env's reward spec "
                f"(keys: {sorted(map(str, present))}); pass in_keys=[<your reward key>]."
            )
        reward_spec[out_key] = leaf_fn(reward_spec[in_key].clone())
    return reward_spec


def shifted_leaf_spec(owner: RewardOffset, spec: TensorSpec) -> TensorSpec:
    """A leaf reward spec as :meth:`RewardOffset.transform_reward_spec
    <torchrl_coin.RewardOffset.transform_reward_spec>` shifts it: an ``Unbounded`` spec as
    it is, a ``Bounded`` one with bounds that cover every shifted reward of the offset in
    force."""
    if isinstance(spec, Unbounded):
        return spec.clone()
    if isinstance(spec, Bounded):
        if owner.gamma is None and owner.terminal != "plain":
            raise ValueError(
                f"RewardOffset(terminal={owner.terminal!r}): the bounds of a Bounded reward "
                "spec include the terminal value, which needs the loss's discount; pass "
                "gamma=<the loss's gamma>."
            )
        b = float(owner.offset)
        # a terminal value lies between 0 and -B / (1 - gamma) in every mode but plain
        gamma = cast(float, owner.gamma)
        f = 0.0 if owner.terminal == "plain" else gamma / (1.0 - gamma)
        low = spec.space.low - b - (b * f if b > 0 else 0.0)
        high = spec.space.high - b - (b * f if b < 0 else 0.0)
        return Bounded(low=low, high=high, shape=spec.shape, dtype=spec.dtype, device=spec.device)
    raise ValueError(
        f"RewardOffset: reward spec of type {type(spec).__name__} cannot be shifted; "
        "use an Unbounded or Bounded float reward spec."
    )
