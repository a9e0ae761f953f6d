"""Small CPU batches that :class:`~torchrl_coin.coin._dual_signals.SignalTracker` keeps as
host values until its next fold."""

from __future__ import annotations

from itertools import repeat
from typing import Any

import torch

__all__ = ["HOST_FRAMES_MAX", "HostFrames"]

#: the most frames of one CPU batch kept as host values (four reads per batch, a tuple per
#: frame); a larger batch is kept as tensor copies, whose cost does not grow with it
HOST_FRAMES_MAX = 64

#: one batch of signals: reward, done flags, episode returns, terminal flags (or ``None``)
Signals = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]


class HostFrames:
    """The signals of small batches on the CPU (what a collector of a few frames per batch
    yields), kept as host values instead of tensor copies: a read there waits for no
    device and costs less than a copy. :meth:`take` turns them into one CPU tensor per
    signal, in order, in the dtypes they were read from; a frame of other dtypes first
    makes those kept so far one batch (:meth:`keep` returns it).

    Examples:
        >>> import torch
        >>> frames = HostFrames()
        >>> one = torch.ones(1, 1)
        >>> frames.keep(one, torch.tensor([[False]]), one * 3, None)
        >>> frames.keep(one * 2, torch.tensor([[True]]), one * 5, None)
        >>> reward, done, ep_reward, terminated = frames.take()
        >>> reward, done, terminated, len(frames)
        (tensor([1., 2.]), tensor([False,  True]), None, 0)
    """

    __slots__ = ("kinds", "values")

    def __init__(self) -> None:
        self.values: list[tuple[Any, Any, Any, Any]] = []
        self.kinds: tuple[Any, ...] = ()

    def __len__(self) -> int:
        return len(self.values)

    @staticmethod
    def applies(
        reward: torch.Tensor,
        done: torch.Tensor,
        ep_reward: torch.Tensor,
        terminated: torch.Tensor | None,
    ) -> bool:
        """Whether the signals are those of up to :data:`HOST_FRAMES_MAX` frames, one value
        of each per frame, all on the CPU."""
        n = reward.numel()
        if (
            n > HOST_FRAMES_MAX
            or done.numel() != n
            or ep_reward.numel() != n
            or not (reward.is_cpu and done.is_cpu and ep_reward.is_cpu)
        ):
            return False
        return terminated is None or (terminated.numel() == n and terminated.is_cpu)

    def keep(
        self,
        reward: torch.Tensor,
        done: torch.Tensor,
        ep_reward: torch.Tensor,
        terminated: torch.Tensor | None,
    ) -> Signals | None:
        """Keeps a batch's signals (:meth:`applies` says they may be), frame by frame in
        storage order; returns the frames kept before as one batch (:meth:`take`) where
        their dtypes differ, else ``None``."""
        kinds = (
            reward.dtype,
            done.dtype,
            ep_reward.dtype,
            None if terminated is None else terminated.dtype,
        )
        before = self.take() if self.values and kinds != self.kinds else None
        self.kinds = kinds
        if reward.numel() == 1:  # one frame per batch: the common case, without lists
            self.values.append(
                (
                    reward.item(),
                    done.item(),
                    ep_reward.item(),
                    None if terminated is None else terminated.item(),
                )
            )
            return before
        self.values.extend(
            zip(
                reward.reshape(-1).tolist(),
                done.reshape(-1).tolist(),
                ep_reward.reshape(-1).tolist(),
                repeat(None) if terminated is None else terminated.reshape(-1).tolist(),
            )
        )
        return before

    def take(self) -> Signals | None:
        """The frames kept, as ``(reward, done, episode return, terminal flags or None)``
        CPU tensors, and forgets them; ``None`` if none is kept."""
        if not self.values:
            return None
        values, kinds = self.values, self.kinds
        self.values = []
        columns = list(zip(*values))
        reward, done, ep_reward = (
            torch.tensor(column, dtype=dtype) for column, dtype in zip(columns[:3], kinds)
        )
        terminated = None if kinds[3] is None else torch.tensor(columns[3], dtype=kinds[3])
        return reward, done, ep_reward, terminated

    def clear(self) -> None:
        """Forgets the frames kept."""
        self.values = []
