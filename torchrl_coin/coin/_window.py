"""The window of recent transitions a probe keeps: whole collected batches, in a ring.

The window holds the latest collected batches whose frames together reach ``keep``
(the fewest such batches, so between ``keep`` and ``keep + last batch - 1`` frames).
Their tensors are copied into one preallocated tensor per key (a ring), so that keeping a
batch allocates nothing and the window read back is a slice of each. Batches whose keys,
shapes, dtypes or device differ from the ring's, or that hold something other than
tensors, are kept as separate entries instead (the same window, with an allocation each).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase, is_non_tensor
from tensordict.utils import NestedKey

__all__ = ["RecentWindow"]

#: one batch kept as its leaves: ``(keys, tensors, frames, device)``, each tensor ``[frames, ...]``
Leaves = tuple[tuple[NestedKey, ...], tuple[torch.Tensor, ...], int, torch.device | None]


class RecentWindow:
    """The latest collected batches that together hold at least ``keep`` frames.

    Examples:
        >>> import torch
        >>> w = RecentWindow()
        >>> for n in (2, 1, 3):
        ...     w.append_leaves(("x",), (torch.arange(n).float().unsqueeze(-1),), n, None, 4)
        >>> w.frames, w.batch()["x"].squeeze(-1)  # the last two batches: 1 + 3 >= 4
        (4, tensor([0., 0., 1., 2.]))
    """

    def __init__(self) -> None:
        self._sizes: deque[int] = deque()  # frames of each kept batch, oldest first
        self.frames = 0  # frames kept
        # the ring: keys, one tensor per key, device, frames ever written into it
        self._keys: tuple[NestedKey, ...] | None = None
        self._ring: tuple[torch.Tensor, ...] = ()
        self._device: torch.device | None = None
        self._written = 0
        # batches kept as entries (a batch the ring cannot hold, and all after it)
        self._entries: deque[TensorDictBase | Leaves] | None = None

    # ------------------------------------------------------------------ writing
    def append_leaves(
        self,
        keys: tuple[NestedKey, ...],
        tensors: tuple[torch.Tensor, ...],
        frames: int,
        device: torch.device | None,
        keep: int,
    ) -> None:
        """Keeps a batch given as its leaves (``tensors[i]`` at ``keys[i]``, ``[frames, ...]``
        each, of a tensordict on ``device``); the window copies them."""
        if self._entries is None and not self._fits(keys, tensors, device):
            if self._keys is None and not self._sizes:
                self._start_ring(keys, tensors, device, frames + keep)
            else:
                self._to_entries()
        if self._entries is not None:
            copies = tuple(t.clone() for t in tensors)
            self._push(frames, keep, (keys, copies, frames, device))
            return
        self._push(frames, keep, None)
        # the ring holds the kept frames (this batch's included): room for them all
        if self.frames > self._ring[0].shape[0]:
            self._grow(self.frames + keep, kept=self.frames - frames)
        size = self._ring[0].shape[0]
        start = self._written % size
        end = start + frames
        for slot, value in zip(self._ring, tensors):
            if end <= size:
                slot[start:end].copy_(value)
            else:  # wraps around the end of the ring
                slot[start:].copy_(value[: size - start])
                slot[: end - size].copy_(value[size - start :])
        self._written += frames

    def append_td(self, batch: TensorDictBase, keep: int) -> None:
        """Keeps a batch given as a flat tensordict (its leaves go to the ring where they can)."""
        keys = tuple(batch.keys(True, True))
        tensors = tuple(batch.get(k) for k in keys)
        # every entry is a tensor or a node of them (a non-tensor leaf is not in ``keys``)
        if all(
            isinstance(v, (torch.Tensor, TensorDictBase)) and not is_non_tensor(v)
            for _, v in batch.items(True)
        ):
            self.append_leaves(keys, tensors, batch.numel(), batch.device, keep)
            return
        if self._entries is None:
            self._to_entries()
        cast(deque, self._entries).append(batch.clone())
        self._push_size(batch.numel(), keep)

    def _push(self, frames: int, keep: int, entry: Leaves | None) -> None:
        if entry is not None:
            cast(deque, self._entries).append(entry)
        self._push_size(frames, keep)

    def _push_size(self, frames: int, keep: int) -> None:
        self._sizes.append(frames)
        self.frames += frames
        while self._sizes and self.frames - self._sizes[0] >= keep:
            self.frames -= self._sizes.popleft()
            if self._entries is not None:
                self._entries.popleft()

    def _fits(
        self,
        keys: tuple[NestedKey, ...],
        tensors: tuple[torch.Tensor, ...],
        device: torch.device | None,
    ) -> bool:
        if self._keys is None or keys != self._keys:
            return False
        # a tensordict without a device holds tensors where they are: the same place
        if device != self._device and device is not None and self._device is not None:
            return False
        # (a tensor on another device is copied to the ring's)
        return all(
            t.shape[1:] == r.shape[1:] and t.dtype == r.dtype for t, r in zip(tensors, self._ring)
        )

    def _start_ring(
        self,
        keys: tuple[NestedKey, ...],
        tensors: tuple[torch.Tensor, ...],
        device: torch.device | None,
        size: int,
    ) -> None:
        self._keys, self._device, self._written = keys, device, 0
        self._ring = tuple(t.new_empty((size, *t.shape[1:])) for t in tensors)

    def _grow(self, size: int, kept: int) -> None:
        """A ring of ``size`` frames holding the last ``kept`` frames written, in order."""
        slices = self._kept_slices(kept)
        joined = [
            torch.cat([p[k] for p in slices], 0) if slices else r[:0]
            for k, r in enumerate(self._ring)
        ]
        self._ring = tuple(
            torch.cat([j, j.new_empty((size - j.shape[0], *j.shape[1:]))], 0) for j in joined
        )
        self._written = kept

    def _to_entries(self) -> None:
        """From here on every batch is a separate entry (the ring's batches become entries)."""
        entries: deque[TensorDictBase | Leaves] = deque()
        if self._keys is not None:
            flat = self._kept_slices(self.frames)
            offset = 0
            joined = [torch.cat([s[k] for s in flat], 0) for k in range(len(self._ring))]
            for n in self._sizes:
                entries.append(
                    (
                        self._keys,
                        tuple(j[offset : offset + n].clone() for j in joined),
                        n,
                        self._device,
                    )
                )
                offset += n
        self._entries = entries
        self._keys, self._ring, self._written = None, (), 0

    def _kept_slices(self, frames: int) -> list[tuple[torch.Tensor, ...]]:
        """The last ``frames`` frames written to the ring, oldest first, as one or two
        slices of each tensor."""
        if self._keys is None or not frames:
            return []
        size = self._ring[0].shape[0]
        start = (self._written - frames) % size
        end = start + frames
        if end <= size:
            return [tuple(r[start:end] for r in self._ring)]
        return [tuple(r[start:] for r in self._ring), tuple(r[: end - size] for r in self._ring)]

    # ------------------------------------------------------------------ reading
    def batch(self) -> TensorDictBase | None:
        """The kept transitions as one tensordict of new tensors (``None``: empty)."""
        if not self.frames:
            return None
        if self._entries is None:
            parts = self._kept_slices(self.frames)
            out = TensorDict({}, batch_size=[self.frames], device=self._device)
            for k, key in enumerate(cast(tuple, self._keys)):
                pieces = [p[k] for p in parts]
                out.set(key, pieces[0].clone() if len(pieces) == 1 else torch.cat(pieces, 0))
            return out
        return _join(list(self._entries))

    def entries(self) -> list[dict[str, Any]]:
        """Each kept batch as the nested dict ``TensorDict.to_dict()`` gives (checkpoints)."""
        if self._entries is None:
            batch = self.batch()
            if batch is None:
                return []
            out, offset = [], 0
            for n in self._sizes:
                out.append(_leaves_dict(self._keys or (), batch[offset : offset + n].clone()))
                offset += n
            return out
        return [
            _leaves_dict(e[0], e) if isinstance(e, tuple) else e.to_dict() for e in self._entries
        ]

    def load(self, entries: Sequence[TensorDictBase]) -> None:
        """Replaces the window by ``entries`` (tensordicts, oldest first), all of them: the
        checkpoint's window is what it kept; the next batches trim it as usual."""
        self.__init__()  # type: ignore[misc]
        total = sum(td.numel() for td in entries)
        for td in entries:
            self.append_td(td, keep=total)


def _join(entries: list[TensorDictBase | Leaves]) -> TensorDictBase:
    """One tensordict of new tensors from batches kept as entries, in order."""
    parts: list[TensorDictBase] = []
    run: list[Leaves] = []
    for entry in entries:
        if isinstance(entry, tuple):
            if run and (run[0][0] != entry[0] or run[0][3] != entry[3]):
                parts.append(_from_leaves(run))
                run = []
            run.append(entry)
            continue
        if run:
            parts.append(_from_leaves(run))
            run = []
        parts.append(entry)
    if run:
        parts.append(_from_leaves(run))
    if len(parts) == 1:
        # built from leaves: new tensors already; a kept tensordict: a copy
        return parts[0] if isinstance(entries[0], tuple) else parts[0].clone()
    merged: list[Any] = parts  # tensordicts: torch.cat stacks them as TensorDicts
    return cast(TensorDictBase, torch.cat(merged, 0))


def _from_leaves(run: list[Leaves]) -> TensorDictBase:
    """One tensordict of the batches in ``run`` (leaves at the same keys), concatenated."""
    keys, _, _, device = run[0]
    out = TensorDict({}, batch_size=[sum(e[2] for e in run)], device=device)
    for i, key in enumerate(keys):
        out.set(key, torch.cat([e[1][i] for e in run], 0))
    return out


def _leaves_dict(keys: Sequence[NestedKey], source: Any) -> dict[str, Any]:
    """The leaves at ``keys`` (of a tensordict, or of a kept ``Leaves`` entry) as the nested
    dict ``TensorDict.to_dict`` gives."""
    if isinstance(source, tuple):
        values = dict(zip(source[0], source[1]))
    else:
        values = {key: source.get(key) for key in keys}
    out: dict[str, Any] = {}
    for key, tensor in values.items():
        path: tuple[Any, ...] = (key,) if isinstance(key, str) else tuple(key)
        node: dict[Any, Any] = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = tensor
    return out
