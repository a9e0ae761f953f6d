"""The recipe's replay buffer on the fast path: the same TorchRL parts with less per-call
overhead on the two calls it makes on every step, the write and the sample.

:class:`LeafwiseTensorStorage` is ``LazyTensorStorage`` with a shortcut for the
two calls a replay buffer makes on every step: ``set`` of a contiguous run of
indices (what ``RoundRobinWriter.extend`` writes) copies each leaf into its slice
instead of the generic ``TensorDict.__setitem__`` with a tensor index, and ``get`` of a
1-d index tensor indexes the stored tensordict directly instead of first slicing it to
the filled length. The stored
values, the length, the last cursor and the mutation counter end up as with the
parent class; any other call (wrap-around, other keys or shapes, an int or
slice cursor, not yet initialised) goes to the parent.

:class:`DirectSampleReplayBuffer` makes ``ReplayBuffer``'s calls itself where they are all
a write or a sample does; :class:`ObservingCompose` is the ``Compose`` of transforms whose
write path only gathers what is written (a :class:`~torchrl_coin.RewardOffset`).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, is_tensor_collection
from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer
from torchrl.envs import Compose, EnvBase

from torchrl_coin._compat import (
    compose_members,
    count_sample,
    has_forward_hooks,
    plain_sample_path,
    replay_lock,
    storage_bookkeeping,
    storage_data,
    storage_filters_keys,
    write_to_buffer,
)

__all__ = ["DirectSampleReplayBuffer", "LeafwiseTensorStorage", "ObservingCompose"]


class LeafwiseTensorStorage(LazyTensorStorage):
    """``LazyTensorStorage`` whose per-step ``set`` and ``get`` skip generic indexing.

    Same constructor and same contents as ``LazyTensorStorage``; see the module
    docstring for what is short-cut and when it falls back.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import ReplayBuffer
        >>> from torchrl_coin.training._fast_buffer import LeafwiseTensorStorage
        >>> rb = ReplayBuffer(storage=LeafwiseTensorStorage(4))
        >>> for i in range(6):
        ...     _ = rb.extend(TensorDict({"x": torch.tensor([[float(i)]])}, batch_size=[1]))
        >>> rb.storage[torch.arange(4)]["x"].squeeze(-1), len(rb)
        (tensor([4., 5., 2., 3.]), 4)
    """

    _leaves: tuple | None = None
    _leaf_keys: tuple | None = None
    _node_sizes: tuple = ()
    _leaves_of: object = None

    def _leaf_pairs(self, data: TensorDictBase) -> tuple | None:
        """The stored leaves matching ``data``'s leaves, or ``None`` if the structure differs."""
        stored = storage_data(self)
        if self._leaf_keys is None or self._leaves_of is not stored:
            self._leaves_of = stored  # re-read after a load_state_dict / re-init
            if not isinstance(stored, TensorDictBase) or stored.batch_dims != 1:
                return None
            keys = tuple(stored.keys(True, True))
            nodes = {k[:-1] for k in keys if isinstance(k, tuple)}
            self._leaf_keys = keys
            self._leaves = tuple(stored.get(k) for k in keys)
            # (node key, number of entries) for the root and every nested tensordict
            self._node_sizes = tuple(
                (node, len(stored.get(node).keys()) if node else len(stored.keys()))
                for node in sorted({(), *nodes})
            )
        # same structure: the same number of entries at every node (checked here)
        # and every stored key present (checked by ``get`` below)
        for node, size in self._node_sizes:
            sub = data.get(node, None) if node else data
            if sub is None or not isinstance(sub, TensorDictBase) or len(sub.keys()) != size:
                return None
        return self._leaves

    def set(self, cursor, data, *, set_cursor: bool = True):
        if (
            self.initialized
            and isinstance(cursor, torch.Tensor)
            and cursor.ndim == 1
            and cursor.numel() > 0
            and type(data) is TensorDict
            and data.batch_dims == 1
            and not storage_filters_keys(self)
        ):
            n = cursor.numel()
            start = int(cursor[0])
            leaves = self._leaf_pairs(data)
            leaf_keys = self._leaf_keys  # set whenever leaves are
            if (
                leaves is not None
                and leaf_keys is not None
                and int(cursor[-1]) == start + n - 1
                and data.batch_size[0] == n
                and start + n <= self.max_size
            ):
                srcs = [data.get(k, None) for k in leaf_keys]
                if all(
                    isinstance(s, torch.Tensor)
                    and s.shape[1:] == d.shape[1:]
                    and s.dtype == d.dtype
                    for s, d in zip(srcs, leaves)
                ):
                    for s, d in zip(srcs, leaves):
                        d[start : start + n].copy_(s)
                    storage_bookkeeping(self, cursor, data, set_cursor=set_cursor)
                    return
        return super().set(cursor, data, set_cursor=set_cursor)

    def get(self, index):
        stored = storage_data(self)
        if (
            self.initialized
            and isinstance(index, torch.Tensor)
            and index.ndim == 1
            and index.dtype == torch.long
            and isinstance(stored, TensorDictBase)
        ):
            return stored[index]
        return super().get(index)


def _no_transform(transform: Any) -> bool:
    """Whether a replay buffer's transform is none: ``None`` or TorchRL's empty ``Compose``,
    which stands for none (told by its members, without ``Compose.__len__``)."""
    return transform is None or (type(transform) is Compose and not compose_members(transform))


class DirectSampleReplayBuffer(ReplayBuffer):
    """``ReplayBuffer`` whose ``sample(batch_size)`` makes TorchRL's calls itself where they
    are all a sample does: a uniform ``RandomSampler``'s index, the read of a
    :class:`LeafwiseTensorStorage`, the transform (none, or an :class:`ObservingCompose`),
    the counters of ``stats()``, under the buffer's lock. That is ``ReplayBuffer.sample``'s
    result, drawn with the same random numbers, without the dispatch around those calls:
    most of it the context that unlocks a sampled batch for its transform, which costs
    more than the reward offset's shift itself (a batch read from a tensor storage is not
    locked; a locked one is unlocked as ``sample`` does). The batch read, a copy of the
    stored entries that only this call holds, goes to an ``ObservingCompose`` as such
    (:meth:`ObservingCompose.call_private`: the offset shifts it in place). Any other call
    or buffer layout (``return_info``, no batch size, a prefetching, pinned or shared
    buffer, another sampler, storage or transform) is ``ReplayBuffer.sample``. Its
    :meth:`extend` writes a plain ``TensorDict`` as directly, after the transform's
    gathering (:meth:`ObservingCompose.gather_written`).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_coin.training._fast_buffer import DirectSampleReplayBuffer, LeafwiseTensorStorage
        >>> rb = DirectSampleReplayBuffer(storage=LeafwiseTensorStorage(8))
        >>> _ = rb.extend(TensorDict({"x": torch.arange(8.0)}, batch_size=[8]))
        >>> _ = torch.manual_seed(0); a = rb.sample(4)["x"]
        >>> _ = torch.manual_seed(0); b = super(DirectSampleReplayBuffer, rb).sample(4)["x"]
        >>> bool((a == b).all())
        True
    """

    def extend(self, data: Any, *, update_priority: bool | None = None) -> torch.Tensor:
        """``ReplayBuffer.extend``; a plain ``TensorDict`` with no transform, or written
        through an :class:`ObservingCompose` whose members all gather what is written
        (:meth:`ObservingCompose.gather_written`, which hands it to them), is written
        directly: without the dispatch context that ``extend`` opens around a transform's
        inverse (it concerns ``TensorDictModule`` calls, which gathering makes none of)."""
        if update_priority is None and type(data) is TensorDict and self.initialized:
            transform = self.transform
            kind = type(transform)
            if kind is ObservingCompose:
                if transform.gather_written(data):
                    return write_to_buffer(self, data)
            elif _no_transform(transform):
                return write_to_buffer(self, data)
        return super().extend(data, update_priority=update_priority)

    def sample(self, batch_size: int | None = None, return_info: bool = False, **kwargs: Any):
        transform = self.transform
        if (
            batch_size is None
            or return_info
            or kwargs
            or type(self.sampler) is not RandomSampler
            or not isinstance(self.storage, LeafwiseTensorStorage)
            or not (type(transform) is ObservingCompose or _no_transform(transform))
            or not plain_sample_path(self)
        ):
            return super().sample(batch_size, return_info, **kwargs)
        storage = self.storage
        with replay_lock(self):
            index, _ = self.sampler.sample(storage, batch_size)
            if index.device != storage.device:  # where the storage's read wants it
                index = index.to(storage.device)
            data = storage.get(index)
        if transform is not None and compose_members(transform):
            if data.is_locked:
                with data.unlock_():
                    data = transform(data)
            elif type(transform) is ObservingCompose and isinstance(index, torch.Tensor):
                # a tensor index reads a copy of the stored entries: nothing else holds it
                data = transform.call_private(data)
            else:
                data = transform(data)
        count_sample(self, index.numel())
        return data


class ObservingCompose(Compose):
    """``Compose`` for a replay buffer whose transforms' inverses (the write path) only
    read the data written and return it unchanged (a
    :class:`~torchrl_coin.RewardOffset` gathers its statistics there): ``extend`` calls
    their inverses on the data itself, without ``Transform.inv``'s dispatch and the
    shallow copy it makes so that an inverse cannot change the caller's tensordict. A
    ``RewardOffset`` gets the data at its buffer write path (``_observe_written``) without
    its inverse's check of whether it sits in an env: this ``Compose`` is a buffer's, never
    an env's.

    The caller (:func:`~torchrl_coin.training.buffer.make_replay_buffer`) uses it only for
    such transforms; anything else is the parent's ``inv``. On the sample path it calls
    each transform's ``forward`` directly where no forward hook is registered (the same
    result without two module-call dispatches per sample); a batch that only the caller
    holds goes through :meth:`call_private`.
    """

    def __len__(self) -> int:
        # asked by the buffer on every extend and sample
        return len(compose_members(self))

    def set_container(self, container) -> None:
        if isinstance(container, EnvBase):  # an env calls inv on its actions, not on data written
            raise ValueError(
                "ObservingCompose is a replay buffer's Compose (its inverse gathers what is "
                "written to the buffer); in an env, use torchrl.envs.Compose."
            )
        super().set_container(container)

    def inv(self, tensordict, *args, **kwargs):
        # a plain TensorDict (what a buffer moves) is told apart before the general check
        plain = type(tensordict) is TensorDict
        if args or kwargs or not (plain or is_tensor_collection(tensordict)):
            return super().inv(tensordict, *args, **kwargs)
        # Compose._inv_call's order (last transform first) over the members themselves; a
        # member that gathers what is written to a buffer is told so directly
        for t in reversed(compose_members(self)):
            written = getattr(type(t), "_observe_written", None)
            tensordict = t._inv_call(tensordict) if written is None else written(t, tensordict)
        return tensordict

    def gather_written(self, tensordict: TensorDictBase) -> bool:
        """:meth:`inv` of data written to the buffer where every member gathers what is
        written (a ``_observe_written`` method: it reads the data and returns it
        unchanged); returns whether it did, ``False`` (nothing called) where a member
        has none."""
        gathers = []
        for t in reversed(compose_members(self)):  # inv's order: last transform first
            written = getattr(type(t), "_observe_written", None)
            if written is None:
                return False
            gathers.append((written, t))
        for written, t in gathers:
            written(t, tensordict)
        return True

    def __call__(self, tensordict, *args, **kwargs):
        # the sample path: each transform's forward in turn, without the module-call
        # dispatch of the Compose and of each transform, where no hook is registered
        plain = type(tensordict) is TensorDict
        if (
            args
            or kwargs
            or not (plain or is_tensor_collection(tensordict))
            or has_forward_hooks(self)
        ):
            return super().__call__(tensordict, *args, **kwargs)
        for t in compose_members(self):
            tensordict = t(tensordict) if has_forward_hooks(t) else t.forward(tensordict)
        return tensordict

    def call_private(self, tensordict):
        """``self(tensordict)`` for a sampled batch that only the caller holds (a copy of
        the stored entries): a member with a path for such a batch (``_forward_private``,
        :class:`~torchrl_coin.RewardOffset`'s in-place shift) takes it."""
        if type(tensordict) is not TensorDict or has_forward_hooks(self):
            return self(tensordict)
        for t in compose_members(self):
            if has_forward_hooks(t):
                tensordict = t(tensordict)
                continue
            private = getattr(type(t), "_forward_private", None)
            tensordict = t.forward(tensordict) if private is None else private(t, tensordict)
        return tensordict
