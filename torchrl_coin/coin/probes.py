"""What the converged trigger measures: a fixed probe set's values and recent TD errors."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from torchrl_coin.coin._window import RecentWindow

__all__ = ["ValueProbe", "module_device"]


class ValueProbe:
    """A fixed probe set of visited states and a window of the latest transitions.

    The probe set is drawn once (the first time it is asked for) and kept, so that its
    mean value tracks how the values move: learning moving them, a COIN iteration
    lowering them by ``b / (1 - gamma)`` and the learner absorbing it. The window holds
    the latest collected transitions: what the greedy policy did lately, whose TD errors
    say whether the values have settled along its trajectories (Definition 5).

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
        # the window of the latest collected batches
        self._window = RecentWindow()
        self._td: list[float] = []  # fallback without a loss module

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
        """Appends a collected batch; keeps the latest batches that hold ``keep`` transitions."""
        flat = batch.reshape(-1)
        if keys:
            flat = flat.select(*keys, strict=False)
        self._window.append_td(flat, keep)

    def keep_recent_leaves(
        self,
        keys: tuple[NestedKey, ...],
        tensors: tuple[torch.Tensor, ...],
        frames: int,
        device: torch.device | None,
        keep: int,
    ) -> None:
        """Appends a collected batch given as its leaves: ``tensors[i]`` (``[frames, ...]``,
        copied by the window) at ``keys[i]``, for a tensordict on ``device``; the same window
        as :meth:`keep_recent` of that tensordict, without building one per batch."""
        self._window.append_leaves(keys, tensors, frames, device, keep)

    @property
    def recent_frames(self) -> int:
        """Transitions in the window."""
        return self._window.frames

    def recent_batch(self) -> TensorDictBase | None:
        """The window's transitions as one tensordict of new tensors (``None``: empty)."""
        return self._window.batch()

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
            "recent": self._window.entries(),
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
        self._window.load(recent)
        self._td = [float(x) for x in state.get("td", [])]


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
