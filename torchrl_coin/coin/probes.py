"""What the converged trigger measures: a fixed probe set's values and recent TD errors."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, cast

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import (  # type: ignore[import-untyped]
    RoundRobinWriter,
    TensorDictRoundRobinWriter,
    TensorStorage,
)

from torchrl_coin._compat import writer_cursor

__all__ = ["BufferWindow", "ValueProbe", "module_device"]

#: one batch of the window kept as its leaves, without building a tensordict for it:
#: ``(keys, tensors, frames, device)``, each tensor ``[frames, ...]``
Leaves = tuple[tuple[NestedKey, ...], tuple[torch.Tensor, ...], int, torch.device | None]


class ValueProbe:
    """A fixed probe set of visited states and a window of the latest transitions.

    The probe set is drawn once (the first time it is asked for) and kept, so that its
    mean value tracks how the values move: learning moving them, a COIN iteration
    lowering them by ``b / (1 - gamma)`` and the learner absorbing it. The window holds
    the latest collected transitions: what the greedy policy did lately, whose TD errors
    say whether the values have settled along its trajectories (Definition 5). The window
    is read from the replay buffer where :meth:`read_window_from` gave it a
    :class:`BufferWindow` (nothing is kept per batch then), else kept from the batches
    handed to :meth:`keep_recent` / :meth:`keep_recent_leaves`.

    Args:
        size (int): states in the probe set.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> probe = ValueProbe(2)
        >>> probe.set_states(TensorDict({"observation": torch.ones(3, 1)}, [3]), ["observation"])
        >>> probe.mean_value(lambda td: torch.tensor([[1.0, 3.0], [0.0, 2.0]]))
        2.5
    """

    def __init__(self, size: int) -> None:
        self.size = int(size)
        self.states: TensorDictBase | None = None
        # the window, one entry per collected batch (a tensordict, or its leaves), and
        # the frames of each entry
        self._recent: deque[TensorDictBase | Leaves] = deque()
        self._recent_sizes: deque[int] = deque()
        self._recent_frames = 0
        self._td: list[float] = []  # fallback without a loss module
        self.window_source: BufferWindow | None = None

    def read_window_from(self, source: BufferWindow | None) -> None:
        """Reads the window from ``source`` (the latest transitions of a replay buffer)
        instead of keeping copies of the collected batches; ``None``: keep copies."""
        self.window_source = source

    def set_states(self, states: TensorDictBase, in_keys: Sequence[NestedKey] | None) -> None:
        """Keeps (a copy of) the first ``size`` of ``states``, only the network's inputs."""
        states = states[: self.size]
        self.states = (states.select(*in_keys, strict=False) if in_keys else states).clone()

    def mean_value(
        self, forward_q: Callable[[TensorDictBase], torch.Tensor | None]
    ) -> float | None:
        """Mean of ``max_a Q(s, a)`` over the probe set (``None`` before it is drawn)."""
        if self.states is None:
            return None
        q = forward_q(self.states.clone())
        return None if q is None else float(q.max(-1).values.mean())

    def keep_recent(
        self, batch: TensorDictBase, keep: int, keys: Sequence[NestedKey] | None
    ) -> None:
        """Appends a collected batch; keeps the latest ``keep`` transitions."""
        flat = batch.reshape(-1)
        if keys:
            flat = flat.select(*keys, strict=False)
        self._append(flat.clone(), flat.numel(), keep)

    def keep_recent_leaves(
        self,
        keys: tuple[NestedKey, ...],
        tensors: tuple[torch.Tensor, ...],
        frames: int,
        device: torch.device | None,
        keep: int,
    ) -> None:
        """Appends a collected batch given as its leaves: ``tensors[i]`` (``[frames, ...]``,
        a copy the window may keep) at ``keys[i]``, for a tensordict on ``device``; the
        same window as :meth:`keep_recent` of that tensordict, without building one per
        batch (it is built when the window is measured)."""
        self._append((keys, tensors, frames, device), frames, keep)

    def _append(self, entry: TensorDictBase | Leaves, frames: int, keep: int) -> None:
        self._recent.append(entry)
        self._recent_sizes.append(frames)
        self._recent_frames += frames
        sizes = self._recent_sizes
        while sizes and self._recent_frames - sizes[0] >= keep:
            self._recent_frames -= sizes.popleft()
            self._recent.popleft()

    def recent_batch(self) -> TensorDictBase | None:
        """The window's transitions as one tensordict of new tensors (``None``: empty)."""
        if self.window_source is not None:
            return self.window_source()
        parts: list[TensorDictBase] = []
        run: list[Leaves] = []
        for entry in self._recent:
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
        if not parts:
            return None
        if len(parts) == 1:
            # built from leaves: new tensors already; a kept tensordict: a copy
            return parts[0] if isinstance(self._recent[0], tuple) else parts[0].clone()
        merged: list[Any] = parts  # tensordicts: torch.cat stacks them as TensorDicts
        return cast(TensorDictBase, torch.cat(merged, 0))

    def observe_td(self, abs_td: torch.Tensor) -> None:
        """Keeps the mean of the last 100 TD-error tensors (used without a loss module)."""
        self._td.append(float(abs_td.mean()))
        del self._td[:-100]

    def recent_td_error(
        self, loss_module: Any, reward_offset: Any, td_error_key: NestedKey
    ) -> float | None:
        """Mean ``|TD error|`` of the window's transitions under the current offset.

        With a ``loss_module`` the loss runs on them without gradients (their rewards
        shifted by ``reward_offset`` first, where the window is kept: on the collector's
        device, as a replay buffer's sample is shifted on the storage's; then the batch
        goes to the loss's device); without one, the kept TD-error means stand in.
        """
        if loss_module is None:
            return sum(self._td) / len(self._td) if self._td else None
        batch = self.recent_batch()
        if batch is None:
            return None
        batch = reward_offset(batch)
        device = module_device(loss_module)
        if device is not None and batch.device != device:
            batch = batch.to(device)
        with torch.no_grad():
            loss_module(batch)
        td = batch.get(td_error_key, None)
        if td is None:
            return None
        return float(td.detach().clamp_min(0).sqrt().mean())

    def state_dict(self) -> dict[str, Any]:
        """The probe set, the window of recent transitions and the kept TD-error means:
        a resumed run measures what the uninterrupted one would."""
        return {
            "states": None if self.states is None else self.states.to_dict(),
            "recent": [
                _leaves_dict(e) if isinstance(e, tuple) else e.to_dict() for e in self._recent
            ],
            "td": list(self._td),
        }

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        """Restores :meth:`state_dict` (a checkpoint that held only the probe set, or
        nothing, loads with an empty window that refills from the next batches)."""
        if state is None or "states" not in state:  # the probe set alone, or none
            state = {"states": state}
        recent = [
            TensorDict.from_dict(td, batch_size=[len(next(iter(_leaves(td))))])
            for td in state.get("recent", [])
        ]
        states = state["states"]
        self.states = None if states is None else TensorDict.from_dict(states)
        self._recent = deque(recent)
        self._recent_sizes = deque(td.numel() for td in recent)
        self._recent_frames = sum(self._recent_sizes)
        self._td = [float(x) for x in state.get("td", [])]


class BufferWindow:
    """The latest ``size`` transitions written to a replay buffer, read from its storage
    when asked for, in the order they were written (fewer while it holds fewer).

    The controller's window of recent transitions when its replay buffer is written in
    the same order as the batches it observes (the recipe's loop, and any loop that
    extends the buffer with each collected batch): the same transitions as copies of
    those batches would give, with nothing copied per batch. In a buffer whose transform
    writes n-step transitions (TorchRL's ``MultiStepTransform``) they are the n-step
    transitions the learner samples, the latest ones written. Build it with :meth:`of`,
    which says where the buffer's layout allows it.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(4))
        >>> for i in range(6):
        ...     _ = rb.extend(TensorDict({"x": torch.tensor([float(i)])}, [1]))
        >>> BufferWindow.of(rb, 3)()["x"]
        tensor([3., 4., 5.])
    """

    def __init__(self, replay_buffer: Any, size: int) -> None:
        self.replay_buffer = replay_buffer
        self.size = int(size)

    @classmethod
    def of(cls, replay_buffer: Any, size: int) -> BufferWindow | None:
        """The window of ``replay_buffer``, or ``None`` where its layout does not say which
        transitions are the latest: a storage other than a one-dimensional tensor storage,
        or a writer other than TorchRL's round-robin writers."""
        storage = getattr(replay_buffer, "storage", None)
        writer = getattr(replay_buffer, "writer", None)
        if not isinstance(storage, TensorStorage) or getattr(storage, "ndim", 1) != 1:
            return None
        if type(writer) not in (RoundRobinWriter, TensorDictRoundRobinWriter):
            return None
        return cls(replay_buffer, size)

    def __call__(self) -> TensorDictBase | None:
        """The latest transitions as one tensordict of new tensors (``None``: empty)."""
        storage = self.replay_buffer.storage
        held = len(storage)
        if held == 0:
            return None
        k = min(self.size, held)
        cursor = writer_cursor(self.replay_buffer)  # the next position written
        index = torch.arange(cursor - k, cursor) % storage.max_size
        return storage[index]


def _from_leaves(run: list[Leaves]) -> TensorDictBase:
    """One tensordict of the batches in ``run`` (leaves at the same keys), concatenated."""
    keys, _, _, device = run[0]
    out = TensorDict({}, batch_size=[sum(e[2] for e in run)], device=device)
    for i, key in enumerate(keys):
        out.set(key, torch.cat([e[1][i] for e in run], 0))
    return out


def _leaves_dict(entry: Leaves) -> dict[str, Any]:
    """A window entry kept as leaves, as the nested dict ``TensorDict.to_dict`` gives."""
    out: dict[str, Any] = {}
    for key, tensor in zip(entry[0], entry[1]):
        path: tuple[Any, ...] = (key,) if isinstance(key, str) else tuple(key)
        node: dict[Any, Any] = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = tensor
    return out


def _leaves(tree: dict[str, Any]):
    """The tensors of a nested ``to_dict()`` dict, depth first."""
    for value in tree.values():
        if isinstance(value, dict):
            yield from _leaves(value)
        else:
            yield value


def module_device(module: Any) -> torch.device | None:
    """The device of a module's first parameter or buffer (``None``: it has none)."""
    if not isinstance(module, torch.nn.Module):
        return None
    for param in module.parameters():
        return param.device
    for buf in module.buffers():
        return buf.device
    return None
