"""Key and reward-spec helpers shared by the reward transforms of torchrl-coin.

A reward transform sees its keys in two layouts: inside an env step it reads
``"reward"`` from the step's ``"next"`` tensordict, in a replay buffer it reads
``("next", "reward")`` from a transition. Users may write either form; these
helpers map one to the other.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import cast

from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Composite, TensorSpec  # type: ignore[import-untyped]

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
