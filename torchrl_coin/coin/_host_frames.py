"""One-frame CPU batches that :class:`~torchrl_coin.coin._dual_signals.SignalTracker`
keeps as host values until its next fold."""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["HostFrames"]

#: one batch of signals: reward, done flags, episode returns, terminal flags (or ``None``)
Signals = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]


class HostFrames:
    """The signals of one-frame batches on the CPU (what a collector of one frame per
    batch yields), kept as host values instead of tensor copies: a read there waits for
    no device and costs less than a copy. :meth:`take` turns them into one CPU tensor per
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
        """Whether the signals are one frame's, all on the CPU."""
        if (
            reward.numel() != 1
            or done.numel() != 1
            or ep_reward.numel() != 1
            or not (reward.is_cpu and done.is_cpu and ep_reward.is_cpu)
        ):
            return False
        return terminated is None or (terminated.numel() == 1 and terminated.is_cpu)

    def keep(
        self,
        reward: torch.Tensor,
        done: torch.Tensor,
        ep_reward: torch.Tensor,
        terminated: torch.Tensor | None,
    ) -> Signals | None:
        """Keeps one frame's signals (:meth:`applies` says they are); returns the frames
        kept before as one batch (:meth:`take`) where their dtypes differ, else ``None``."""
        kinds = (
            reward.dtype,
            done.dtype,
            ep_reward.dtype,
            None if terminated is None else terminated.dtype,
        )
        before = self.take() if self.values and kinds != self.kinds else None
        self.kinds = kinds
        self.values.append(
            (
                reward.item(),
                done.item(),
                ep_reward.item(),
                None if terminated is None else terminated.item(),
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
