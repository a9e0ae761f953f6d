"""The one place where TorchRL internals are read or written.

Everything here touches a name TorchRL (or tensordict) does not document as public. Each function is
small and guarded by ``tests/test_compat.py``, which fails with a message naming the
internal when a TorchRL release renames or removes it. Nothing else in the package
reads an underscored TorchRL or tensordict attribute.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data.replay_buffers.storages.utils import _collate_id  # type: ignore[import-untyped]
from torchrl.trainers import TrainerHookBase

__all__ = [
    "TrainerHookBase",
    "built_value_estimator",
    "compose_members",
    "count_sample",
    "disable_private_key_filter",
    "entries",
    "has_forward_hooks",
    "multistep_window",
    "plain_sample_path",
    "reduce_loss",
    "replace_entry",
    "replay_lock",
    "set_multistep_window",
    "set_writer_cursor",
    "soft_update_keys",
    "storage_bookkeeping",
    "storage_data",
    "storage_filters_keys",
    "write_to_buffer",
    "writer_cursor",
]


def entries(tensordict: TensorDict) -> dict[str, Any]:
    """The entries of a plain ``TensorDict`` by string key: the dict it keeps them in
    (``TensorDict._tensordict``), to be read, never written (a write would skip every
    check of ``set``). A read of an absent key there is a dict miss, where tensordict's
    ``_get_str`` raises and catches a ``KeyError``."""
    return tensordict._tensordict


def replace_entry(
    tensordict: TensorDict, key: str, value: torch.Tensor, *, shaped_like_entries: bool = False
) -> None:
    """``tensordict.set(key, value)`` for a plain ``TensorDict`` and a string key, without
    the key parsing of the public ``set`` (``TensorDict._set_str``); a locked tensordict
    refuses it, as ``set`` does. The value is checked against the batch size and device
    unless ``shaped_like_entries``: the caller made it from an entry of ``tensordict``
    with that entry's shape and device (the check would compare what is known equal)."""
    tensordict._set_str(key, value, inplace=False, validated=shaped_like_entries)


def built_value_estimator(loss_module) -> Any:
    """The value estimator a TorchRL loss has built (``make_value_estimator``, or its first
    forward pass), or ``None``; unlike the public ``value_estimator`` property, reading it
    never builds a default one."""
    return getattr(loss_module, "_value_estimator", None)


def writer_cursor(replay_buffer) -> int:
    """The next write position of a replay buffer's round-robin writer.

    Read through the writer's public ``state_dict()``, whose ``"_cursor"`` entry is
    TorchRL's own name for it.
    """
    return int(replay_buffer.writer.state_dict().get("_cursor", 0))


def set_writer_cursor(replay_buffer, cursor: int) -> None:
    """Sets the writer's next write position (through its public ``load_state_dict``)."""
    replay_buffer.writer.load_state_dict({"_cursor": int(cursor)})


def multistep_window(transform) -> TensorDictBase | None:
    """The last ``n - 1`` steps a ``MultiStepTransform`` keeps between two ``extend`` calls
    (``None`` before the first one, or after :func:`set_multistep_window` with ``None``)."""
    return transform._buffer


def set_multistep_window(transform, window: TensorDictBase | None) -> None:
    """Replaces the window of :func:`multistep_window` (``None``: start a new trajectory)."""
    transform._buffer = window


def disable_private_key_filter(collector) -> bool:
    """Turns off the collector's per-batch removal of ``"_..."`` keys; returns whether the
    collector had that switch (``False``: nothing changed)."""
    if not hasattr(collector, "_exclude_private_keys"):
        return False
    collector._exclude_private_keys = False
    return True


#: torch's module-level hook registries (dicts torch fills in place)
_MODULE = torch.nn.modules.module


def has_forward_hooks(module: torch.nn.Module) -> bool:
    """Whether calling ``module`` would run a forward hook, its own or a global one (torch's
    module-level hook registries); ``True`` where torch no longer has those names, so a
    caller that skips ``Module.__call__`` only where this is ``False`` stays correct."""
    try:
        return bool(
            module.__dict__["_forward_hooks"]
            or module.__dict__["_forward_pre_hooks"]
            or _MODULE._global_forward_hooks
            or _MODULE._global_forward_pre_hooks
        )
    except (AttributeError, KeyError):
        return True


def compose_members(compose) -> Any:
    """The transforms of a TorchRL ``Compose``, in order, as a view of the dict its
    ``ModuleList`` keeps them in (``len``, iteration and ``reversed`` without the list's
    Python-level methods): the public ``transforms`` goes through
    ``Transform.__getattr__``, which costs more than the rest of a replay buffer's call to
    a one-transform ``Compose``. A view: transforms added later are in it."""
    return compose._modules["transforms"]._modules.values()


def reduce_loss(loss_module, loss: torch.Tensor, tensordict, weights) -> torch.Tensor:
    """A TorchRL loss module's own reduction of a per-sample loss (its ``reduction``, the
    input's loss mask, the given importance ``weights``), as its ``forward`` reduces."""
    return loss_module._reduce_loss(loss, tensordict=tensordict, weights=weights)


def soft_update_keys(updater) -> list[tuple[str, str, tuple[str, ...]]]:
    """``(source, target, key)`` for every pair of tensors a ``SoftUpdate`` moves: the
    loss's attribute names of the source and the target parameters (e.g.
    ``"value_network_params"``, ``"target_value_network_params"``) and the key of the
    tensor in both. Only the pairs ``SoftUpdate.init_`` kept (distinct tensors)."""
    out = []
    for key in updater._sources.keys(True, True):
        key = (key,) if isinstance(key, str) else tuple(key)
        out.append((key[0], "target_" + key[0], key[1:]))
    return out


def storage_data(storage) -> Any:
    """The tensordict a ``LazyTensorStorage`` holds (``None`` before the first write)."""
    return storage._storage if storage.initialized else None


def storage_filters_keys(storage) -> bool:
    """Whether a ``LazyTensorStorage`` keeps only some keys of what it stores (its
    ``storage_keys``)."""
    return storage._storage_keys is not None


def storage_bookkeeping(storage, cursor: torch.Tensor, data, *, set_cursor: bool) -> None:
    """What ``LazyTensorStorage.set`` records besides the data: the last cursor and the
    filled length (with ``set_cursor``), and the mutation counter."""
    if set_cursor:
        storage._set_last_cursor(cursor)
        storage._get_new_len(data, cursor)
    storage._bump_mutation_revision()


def plain_sample_path(replay_buffer) -> bool:
    """Whether ``ReplayBuffer.sample`` of this buffer makes only its core calls: the
    sampler's index, the storage's read (the storage's default collate, for a tensor
    storage the batch as read), the transform, the counters of ``stats()``. Not where it
    prefetches, pins memory, expands a sample unit, tracks generations, waits for an
    asynchronous write, is shared between processes or is shut down."""
    rb = replay_buffer
    return not (
        rb._prefetch
        or rb._pin_memory
        or rb._sample_unit is not None
        or rb._sample_dependency is not None
        or rb._service_shutdown
        or rb.shared
        or getattr(rb._writer, "tracks_generations", False)  # not every writer has it
        or rb._collate_fn is not _collate_id
    )


def write_to_buffer(replay_buffer, data) -> torch.Tensor:
    """What ``ReplayBuffer.extend`` does after its transform's inverse: the write of
    ``data`` through the writer and the sampler, under the buffer's locks
    (``ReplayBuffer._extend``); returns the indices written."""
    return replay_buffer._extend(data, update_priority=None)


def replay_lock(replay_buffer) -> Any:
    """The lock ``ReplayBuffer.sample`` holds while it draws and reads (a writer in another
    thread waits for it)."""
    return replay_buffer._replay_lock


def count_sample(replay_buffer, items: int) -> None:
    """Counts one sample of ``items`` in the buffer's ``stats()``, as ``ReplayBuffer.sample``
    does after each draw (from torchrl 0.15; an older release counts no samples, and
    neither does this)."""
    increment = getattr(replay_buffer, "_increment_counter", None)
    if increment is None:
        return
    increment("_sample_call_count_value", 1)
    increment("_sampled_item_count_value", items)
