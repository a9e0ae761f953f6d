"""Checks of the pure-torch prioritized sampler's arguments, indices and priorities.

Private: :class:`~torchrl_coin.replay._torch_prioritized.TorchPrioritizedSampler` validates
everything it is given with these before changing any state, so a call that raises
leaves the sampler as it was.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torchrl.data.replay_buffers.storages import Storage  # type: ignore[import-untyped]

__all__ = ["check_nonnegative_number", "check_sampler_args", "checked_update", "flat_index"]

_REDUCTIONS = ("max", "min", "median", "mean")


def check_sampler_args(max_capacity: Any, dtype: Any, reduction: Any, generator: Any) -> None:
    """Raises ``ValueError`` unless the sampler's ``max_capacity``, ``dtype``,
    ``reduction`` and ``generator`` are valid (see ``TorchPrioritizedSampler``)."""
    if isinstance(max_capacity, bool) or not isinstance(max_capacity, int) or max_capacity < 1:
        raise ValueError(
            f"TorchPrioritizedSampler: max_capacity must be an integer >= 1, got {max_capacity!r}."
        )
    if dtype not in (torch.float32, torch.float64):
        raise ValueError(
            f"TorchPrioritizedSampler: dtype must be torch.float32 or torch.float64, got {dtype}."
        )
    if reduction not in _REDUCTIONS:
        raise ValueError(
            f"TorchPrioritizedSampler: reduction must be one of {_REDUCTIONS}, got {reduction!r}."
        )
    if generator is not None and not isinstance(generator, torch.Generator):
        raise ValueError(
            f"TorchPrioritizedSampler: generator must be a torch.Generator, got {generator!r}."
        )


def check_nonnegative_number(name: str, value: Any) -> float:
    """``value`` as a float, if it is a finite real number ``>= 0`` (``ValueError`` otherwise).

    Examples:
        >>> check_nonnegative_number("alpha", 1)
        1.0
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"TorchPrioritizedSampler: {name} must be a number, got {value!r}.")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"TorchPrioritizedSampler: {name} must be finite and >= 0, got {value!r}.")
    return value


def flat_index(index: Any, storage: Storage | None, device: torch.device) -> torch.Tensor:
    """Index as a 1-d long tensor of flat positions (``-1`` entries kept).

    Coordinates ``[..., storage.ndim]`` (or a tuple of coordinate tensors) are mapped
    to row-major positions of ``storage.shape``; a coordinate with a negative entry
    becomes ``-1``.

    Examples:
        >>> import torch
        >>> from types import SimpleNamespace
        >>> storage = SimpleNamespace(shape=torch.Size([2, 3]))  # anything with a shape
        >>> flat_index(torch.tensor([[0, 2], [1, 0], [-1, 1]]), storage, torch.device("cpu"))
        tensor([ 2,  3, -1])
    """
    if isinstance(index, tuple):
        index = torch.stack([torch.as_tensor(i) for i in index], -1)
    index = torch.as_tensor(index, device=device)
    if index.dtype.is_floating_point or index.dtype.is_complex or index.dtype == torch.bool:
        raise ValueError(
            f"TorchPrioritizedSampler: index must hold integers, got dtype {index.dtype}."
        )
    index = index.long()
    if index.ndim > 1:
        shape = getattr(storage, "shape", None)
        if shape is None:
            raise ValueError(
                "TorchPrioritizedSampler: a multi-dimensional index needs the storage "
                "(pass storage=...; ReplayBuffer.update_priority does)."
            )
        if index.shape[-1] != len(shape):
            raise ValueError(
                f"TorchPrioritizedSampler: index of shape {tuple(index.shape)} does not "
                f"address a storage of shape {tuple(shape)}."
            )
        invalid = (index < 0).any(-1)
        dims = torch.as_tensor(tuple(shape), dtype=torch.long, device=index.device)
        outside = ~invalid & (index >= dims).any(-1)
        if bool(outside.any()):
            raise IndexError(
                f"TorchPrioritizedSampler: index {index[outside][0].tolist()} is out of "
                f"range for a storage of shape {tuple(shape)}. Nothing was updated."
            )
        strides = [math.prod(shape[d + 1 :]) for d in range(len(shape))]
        stride = torch.as_tensor(strides, dtype=torch.long, device=index.device)
        index = torch.where(invalid, -1, (index * stride).sum(-1))
    return index.reshape(-1)


def checked_update(
    flat: torch.Tensor,
    priority: float | torch.Tensor,
    *,
    max_capacity: int,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The ``(positions, priorities)`` to write for an update, or ``None`` if there are none.

    ``flat`` comes from :func:`flat_index`; ``priority`` is one value for all or one per
    position. Negative positions are skipped; of duplicate positions the last wins.
    Priorities come back as float64, one per distinct position.

    Raises:
        ValueError: a priority that is NaN, infinite, negative or not real, or a
            priority count that does not match the index count.
        IndexError: a position at or past ``max_capacity``.

    Examples:
        >>> import torch
        >>> checked_update(torch.tensor([3, -1, 1, 3]), torch.tensor([1.0, 2.0, 3.0, 4.0]),
        ...                max_capacity=4, device=torch.device("cpu"))
        (tensor([1, 3]), tensor([3., 4.], dtype=torch.float64))
    """
    if isinstance(priority, (int, float)) and not isinstance(priority, bool):
        prio = torch.tensor(float(priority), dtype=torch.float64, device=device)
    else:
        prio = torch.as_tensor(priority).detach()
        if prio.dtype == torch.bool or prio.is_complex():
            raise ValueError(
                f"TorchPrioritizedSampler: priorities must be real numbers, got dtype {prio.dtype}."
            )
        prio = prio.to(device=device, dtype=torch.float64)
    n = flat.numel()
    if prio.numel() == 1:
        prio = prio.reshape(()).expand(flat.shape)
    elif prio.numel() == n:
        prio = prio.reshape(flat.shape)
    else:
        raise ValueError(
            "TorchPrioritizedSampler.update_priority: expected one priority or one per "
            f"index ({n} indices), got a priority of shape {tuple(prio.shape)}."
        )
    if n == 0:
        return None
    lo, hi = torch.aminmax(prio)  # NaN propagates into both
    if not (float(lo) >= 0 and float(hi) < math.inf):
        bad = ~(prio >= 0) | (prio == math.inf)
        first = int(bad.nonzero()[0, 0])
        raise ValueError(
            "TorchPrioritizedSampler.update_priority: priorities must be finite and "
            f">= 0; got {float(prio[first])} at position {first} (index "
            f"{int(flat[first])}). Nothing was updated."
        )
    lo, hi = torch.aminmax(flat)
    if int(lo) < 0:  # skipped entries (TorchRL's MaxValueWriter writes -1)
        keep = flat >= 0
        flat, prio = flat[keep], prio[keep]
        if flat.numel() == 0:
            return None
    if int(hi) >= max_capacity:
        raise IndexError(
            f"TorchPrioritizedSampler.update_priority: index {int(hi)} is out of range "
            f"for max_capacity={max_capacity}. Nothing was updated."
        )
    if flat.numel() > 1:  # duplicates: the last occurrence wins, deterministically
        unique, inverse = torch.unique(flat, return_inverse=True)
        if unique.numel() < flat.numel():
            last = torch.full_like(unique, -1).scatter_reduce_(
                0, inverse, torch.arange(flat.numel(), device=flat.device), "amax"
            )
            flat, prio = unique, prio[last]
    return flat, prio
