"""Where :class:`~torchrl_coin.RewardOffset` reads a batch of stored transitions: the keys
of the reward, the terminal flag and the n-step count, the reads through them, and
whether the transform sits in an env or a replay buffer."""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs import EnvBase  # type: ignore[import-untyped]
from torchrl.envs.transforms import Compose  # type: ignore[import-untyped]

from torchrl_coin._compat import entries
from torchrl_coin.transforms._keys import _as_tuple, transition_key

__all__ = ["TransitionKeys", "plain_transition", "read_transitions", "sits_in_env"]

#: a terminal flag's key and the ``(reward, out)`` key pairs of a stored transition
_Keys = tuple[NestedKey, list[tuple[NestedKey, NestedKey]]]


class TransitionKeys:
    """A reward transform's keys as a stored transition holds them.

    ``full``: the terminal flag's key and the ``(reward, out)`` pairs, each under
    ``"next"``; ``nested``: the same keys inside the transition's ``"next"``
    tensordict; ``plain``: ``(reward, out, terminal flag, steps)`` where there is one
    reward key and all four are strings there (the direct reads of
    :func:`plain_transition`), else ``None``. ``settings``: what they were made from,
    ``(terminated_key, steps_key, in_keys, out_keys)`` as the transform held them (a
    transform compares them with its own and makes the keys again when they differ).
    """

    __slots__ = ("full", "nested", "plain", "settings")

    def __init__(
        self,
        terminated_key: NestedKey,
        steps_key: NestedKey,
        in_keys: Sequence[NestedKey],
        out_keys: Sequence[NestedKey],
    ) -> None:
        self.settings = (terminated_key, steps_key, list(in_keys), list(out_keys))
        terminated = transition_key(terminated_key)
        pairs = [(transition_key(i), transition_key(o)) for i, o in zip(in_keys, out_keys)]
        under: list[tuple[NestedKey, NestedKey]] = [
            (_under_next(i), _under_next(o)) for i, o in pairs
        ]
        self.full: _Keys = (terminated, list(pairs))
        self.nested: _Keys = (_under_next(terminated), under)
        self.plain: tuple[str, str, str, str] | None = None
        names = [*(k for pair in under for k in pair), self.nested[0], steps_key]
        if len(under) == 1 and all(isinstance(k, str) for k in names):
            plain = (under[0][0], under[0][1], self.nested[0], steps_key)
            self.plain = cast(tuple[str, str, str, str], plain)


def read_transitions(
    keys: TransitionKeys,
    tensordict: TensorDictBase,
    where: str,
    *,
    terminal: str | None,
    steps_key: NestedKey,
) -> tuple[TensorDictBase, torch.Tensor | None, torch.Tensor | None, list]:
    """What a batch of transitions holds for the offset: the tensordict the keys are read
    from and written to (its ``"next"`` sub-tensordict where it has one), the terminal
    flags (read where ``terminal``, the transform's terminal mode, is given), the n-step
    counts and ``(reward, out_key)`` pairs (``out_key`` in that tensordict). Missing keys
    raise a ``KeyError`` saying what to store or pass (``where``: the batch's name)."""
    nxt = tensordict.get("next", None)
    # every key is under "next": read it there
    source, (terminated_key, reward_keys) = (
        (tensordict, keys.full) if nxt is None else (nxt, keys.nested)
    )
    terminated = None
    if terminal is not None:
        terminated = source.get(terminated_key, None)
        if terminated is None:
            raise KeyError(
                f"RewardOffset(terminal={terminal!r}): terminal flag "
                f"{keys.full[0]!r} not found in the {where}; "
                "store it in the replay buffer or pass terminated_key=<your key>."
            )
    steps = tensordict.get(steps_key, None)
    rewards = []
    for rkey, okey in reward_keys:
        reward = source.get(rkey, None)
        if reward is None:
            full = rkey if nxt is None else ("next", *_as_tuple(rkey))
            raise KeyError(
                f"RewardOffset: reward key {full!r} not found in the {where} "
                f"(keys: {list(tensordict.keys(True, True))}); pass in_keys=[<your reward key>]."
            )
        rewards.append((reward, okey))
    return source, terminated, steps, rewards


def plain_transition(
    keys: TransitionKeys, tensordict: Any, reads_terminal: bool
) -> tuple[TensorDict, torch.Tensor, torch.Tensor | None, str] | None:
    """The common case of :func:`read_transitions`, read directly: a plain
    ``TensorDict`` of 1-step transitions (no steps key) with a ``"next"`` ``TensorDict``
    holding the one reward key and (where ``reads_terminal``) the terminal flag, all
    string keys. Returns ``(next tensordict, reward, terminal flags or None, out key)``;
    ``None`` where another case applies or a key is missing (:func:`read_transitions`
    reads it, or says what is missing)."""
    plain = keys.plain
    if plain is None or type(tensordict) is not TensorDict:
        return None
    reward_key, out_key, terminated_key, steps_key = plain
    items = entries(tensordict)
    nxt = items.get("next")
    if type(nxt) is not TensorDict or steps_key in items:
        return None
    inner = entries(nxt)
    reward = inner.get(reward_key)
    if type(reward) is not torch.Tensor:
        return None
    terminated = None
    if reads_terminal:
        terminated = inner.get(terminated_key)
        if type(terminated) is not torch.Tensor:
            return None
    return nxt, reward, terminated, out_key


def _under_next(key: tuple[str, ...]) -> str | tuple[str, ...]:
    """A stored transition's key as read in its ``"next"`` tensordict."""
    return key[1] if len(key) == 2 else key[1:]


def sits_in_env(transform: Any) -> bool:
    """Whether ``transform`` sits in a :class:`~torchrl.envs.TransformedEnv` (through any
    ``Compose``), not in a replay buffer."""
    ref = transform.__dict__.get("_container")
    while ref is not None:
        container = ref() if isinstance(ref, weakref.ref) else ref
        if isinstance(container, EnvBase):
            return True
        if not isinstance(container, Compose):
            return False
        ref = container.__dict__.get("_container")
    return False
