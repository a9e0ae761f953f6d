"""The replay buffer of the DQN recipe: building it, drawing minibatches, saving its state.

The buffer is TorchRL's ``ReplayBuffer`` (``TensorDictReplayBuffer`` with prioritized
replay; on the fast path :class:`~torchrl_coin.training._fast_buffer.DirectSampleReplayBuffer`,
the same samples with less dispatch) over a ``LazyTensorStorage``, with the strategy's
reward transforms after TorchRL's ``MultiStepTransform`` for n-step returns. Its state for a checkpoint is the
filled part of the storage, the writer's cursor, the sampler's state and the n-step
transform's pending window.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import Compose, MultiStepTransform
from torchrl.objectives import DQNLoss

from torchrl_coin._compat import (
    multistep_window,
    set_multistep_window,
    set_writer_cursor,
    writer_cursor,
)
from torchrl_coin.experimental.reward_offset import AbsorbingRewardOffset
from torchrl_coin.training._fast_buffer import (
    DirectSampleReplayBuffer,
    LeafwiseTensorStorage,
    ObservingCompose,
)
from torchrl_coin.training.config import DQNConfig
from torchrl_coin.transforms._keys import transition_key
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = [
    "load_replay_state",
    "make_replay_buffer",
    "minibatches",
    "replay_state",
    "reset_multistep_windows",
    "stored_keys",
]


def make_replay_buffer(config: DQNConfig, transforms: list) -> ReplayBuffer:
    """The run's buffer: ``MultiStepTransform`` (``n_steps > 1``), then ``transforms``."""
    rb_transforms = []
    if config.n_steps > 1:
        rb_transforms.append(MultiStepTransform(n_steps=config.n_steps, gamma=config.gamma))
    rb_transforms += [t for t in transforms if t is not None]
    storage_cls = LeafwiseTensorStorage if config.fast else LazyTensorStorage
    rb_cls = (
        TensorDictReplayBuffer
        if config.prioritized
        else DirectSampleReplayBuffer
        if config.fast
        else ReplayBuffer
    )
    transform: Any = (
        Compose(*rb_transforms) if len(rb_transforms) > 1 else (rb_transforms or [None])[0]
    )
    if config.fast and rb_transforms and all(type(t) in _OBSERVING for t in rb_transforms):
        # their inverses only read what is written: no defensive copy per extend
        transform = ObservingCompose(*rb_transforms)
    return rb_cls(
        storage=storage_cls(config.buffer_size),
        sampler=_prioritized_sampler(config) if config.prioritized else None,
        # fast path: the batch size is given to each sample() (one call may draw several)
        batch_size=None if config.fast else config.batch_size,
        transform=transform,
    )


#: the buffer transforms whose inverse reads the data written and returns it unchanged
_OBSERVING = (RewardOffset, AbsorbingRewardOffset)


def _prioritized_sampler(config: DQNConfig):
    from torchrl_coin.replay import prioritized_sampler

    return prioritized_sampler(config.buffer_size, alpha=0.6, beta=0.4)


#: what TorchRL's ``MultiStepTransform`` adds to each stored n-step transition
MULTISTEP_OUT_KEYS = ("steps_to_next_obs", "gamma", "nonterminal", ("next", "original_reward"))


def stored_keys(loss: DQNLoss, offset: RewardOffset | None, *, n_step: bool = False) -> list:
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
    if offset is not None:
        for k in offset.in_keys:
            keys.add(transition_key(k))
    return sorted(keys, key=str)


def _unravel(key: Any) -> Any:
    return key if isinstance(key, str) else tuple(key) if len(key) > 1 else key[0]


def minibatches(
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


def replay_state(rb: ReplayBuffer) -> dict[str, Any]:
    """The filled part of the buffer's storage, its write cursor and the sampler's state."""
    storage = rb.storage
    n = len(storage)
    data = storage[torch.arange(n)] if n else None
    state: dict[str, Any] = {
        "len": n,
        "data": data.to_dict() if data is not None else None,
        "cursor": writer_cursor(rb),
        "sampler": rb.sampler.state_dict(),
    }
    # TorchRL's n-step transform keeps the last n-1 steps between two extend calls
    for i, t in enumerate(_rb_transforms(rb)):
        window = multistep_window(t) if isinstance(t, MultiStepTransform) else None
        if window is not None:
            state[f"multistep_{i}"] = window.to_dict()
    return state


def load_replay_state(rb: ReplayBuffer, state: dict[str, Any], keys: list | None = None) -> None:
    """Restores :func:`replay_state`. ``keys``: what this run keeps of each frame (a
    checkpoint written when an n-step run still stored every key is reduced to it)."""
    n = int(state["len"])
    if n:
        data = TensorDict.from_dict(state["data"], batch_size=[n])
        if keys is not None:
            data = data.select(*keys, *MULTISTEP_OUT_KEYS, strict=False)
        rb.storage.set(torch.arange(n), data)
    set_writer_cursor(rb, int(state["cursor"]))
    rb.sampler.load_state_dict(state["sampler"])
    for i, t in enumerate(_rb_transforms(rb)):
        key = f"multistep_{i}"
        if key in state:
            buf = state[key]
            window = TensorDict.from_dict(buf, batch_size=[next(iter(_leaves(buf))).shape[0]])
            if keys is not None:
                window = window.select(*keys, strict=False)
            set_multistep_window(t, window)


def reset_multistep_windows(rb: ReplayBuffer) -> None:
    """Drops the n-step transforms' pending steps (the next frame starts a new trajectory)."""
    for t in _rb_transforms(rb):
        if isinstance(t, MultiStepTransform):
            set_multistep_window(t, None)


def _leaves(d: dict) -> Any:
    for v in d.values():
        if isinstance(v, dict):
            yield from _leaves(v)
        else:
            yield v


def _rb_transforms(rb: ReplayBuffer) -> list:
    t = rb.transform
    if t is None:
        return []
    if isinstance(t, Compose):
        return list(t.transforms)
    return [t]
