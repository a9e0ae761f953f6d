"""The median sample of ``RewardOffset(cap="median")``: the first :data:`CAP_SAMPLE`
non-terminal rewards written, appended without a host read (:func:`sample_extend`), their
median (:func:`sample_median`), and the host-side bookkeeping that keeps small CPU writes
cheap (how full the sample is known to be; a two-heap copy of it whose median is a push)."""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from typing import Any

import torch

__all__ = [
    "CAP_SAMPLE",
    "HOST_WRITE_MAX",
    "FillState",
    "HostMedian",
    "sample_extend",
    "sample_median",
]

#: how many non-terminal rewards (the first ones written) ``cap="median"`` reads
CAP_SAMPLE = 10_000

#: the most rewards of one CPU write that are read on the host: a heap push each, where the
#: tensor ops cost about the same for any write up to thousands of rewards (at 128 rewards
#: the pushes cost no more than the tensor ops on 2 CPU cores, and spare the next sample a
#: remaking of the shift's constants)
HOST_WRITE_MAX = 128


@torch.no_grad()
def sample_extend(
    sample: torch.Tensor, count: torch.Tensor, values: torch.Tensor, keep: torch.Tensor
) -> None:
    """Appends the entries of ``values`` where ``keep`` is true to a fixed-size sample, in
    order, until it is full; ``count`` (a 0-d long tensor) is how many it holds.

    Masked tensor ops only: no host read, so a write on an accelerator does not wait.

    Examples:
        >>> import torch
        >>> sample, count = torch.zeros(3), torch.tensor(0)
        >>> sample_extend(sample, count, torch.tensor([5.0, 6.0, 7.0]), torch.tensor([True, False, True]))
        >>> sample_extend(sample, count, torch.tensor([8.0, 9.0]), torch.tensor([True, True]))
        >>> sample, count
        (tensor([5., 7., 8.]), tensor(3))
    """
    size = sample.numel()
    values = values.reshape(-1).to(sample.dtype)
    keep = keep.reshape(-1)
    position = count + torch.cumsum(keep, 0) - 1
    accept = keep & (position < size)
    # rejected entries go to one extra slot past the end, which is dropped
    index = torch.where(accept, position, torch.full_like(position, size))
    scratch = torch.cat([sample.reshape(-1), sample.new_zeros(1)])
    scratch.scatter_(0, index, values)
    sample.copy_(scratch[:size].reshape(sample.shape))
    count.add_(accept.sum())


def sample_median(sample: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """The median of the first ``count`` entries of ``sample`` (the lower of the two middle
    values for an even count, as :func:`torch.median`); NaN while it is empty. No host read.

    Examples:
        >>> import torch
        >>> sample_median(torch.tensor([3.0, -1.0, 2.0, 0.0]), torch.tensor(3))
        tensor(2.)
    """
    filled = torch.arange(sample.numel(), device=sample.device) < count
    return torch.where(filled, sample.reshape(-1), torch.nan).nanmedian()


class FillState:
    """Host-side bookkeeping of the median sample of a :class:`StepRewardCap`.

    ``full``: the sample is known to be full; ``written``: rewards written so far;
    ``next_check``: the count of written rewards at which how many it holds is next read;
    ``bound``: at least how many entries it holds (exact where read); ``padded``: the
    sample with NaN past its count (what its median reads), kept beside the buffers and
    made again whenever they changed other than by a write; ``padded_of``: the
    (sample, count, their versions) it was made from; ``count_view``: the count as a
    1-element view (the slot a one-reward write goes to).
    """

    __slots__ = (
        "bound",
        "count_view",
        "full",
        "host",
        "next_check",
        "padded",
        "padded_of",
        "written",
    )

    def __init__(self) -> None:
        self.full = False
        self.written = 0
        self.next_check = CAP_SAMPLE
        self.bound = 0
        self.padded: torch.Tensor | None = None
        self.padded_of: tuple[Any, ...] = ()
        self.count_view = torch.zeros(1, dtype=torch.long)
        self.host: HostMedian | None = None

    def wrote(self, n: int, held: Callable[[], int]) -> None:
        """Counts ``n`` rewards written; once their count reaches the next check, reads how
        many the sample holds (``held()``) and whether it is full."""
        self.bound = min(self.bound + n, CAP_SAMPLE)
        self.written += n
        if self.written >= self.next_check:
            self.bound = held()
            self.full = self.bound >= CAP_SAMPLE
            self.next_check = self.written + CAP_SAMPLE // 10

    def wrote_on_host(self, n: int, held: int) -> None:
        """Counts ``n`` rewards written through a :class:`HostMedian`, which knows how many
        the sample holds (``held``): no read needed to tell whether it is full."""
        self.written += n
        self.bound = held
        self.full = held >= CAP_SAMPLE


class HostMedian:
    """A host-side copy of a CPU median sample, for small writes: the values it holds
    in two heaps (the lower half as negated values, the upper half), so that the median
    of a write is a heap push instead of a ``nanmedian`` over the whole sample, and the
    cap as last written, so that a write that does not change it leaves its tensor (and
    its version counter) alone.

    A write goes to the sample and its count through NumPy views of their memory (a
    store, not a tensor op; the tensors hold the same values at once, and their version
    counters do not move). It keeps the buffers it was read from and their versions;
    any other change (a load, a write by the tensor ops, a move) replaces a buffer or
    moves a version, and it is read again from the buffers (:meth:`current` says when).
    """

    __slots__ = (
        "cap",
        "cap_tensor",
        "count",
        "count_np",
        "held",
        "high",
        "low",
        "negative_zeros",
        "positive_zeros",
        "sample",
        "sample_np",
        "size",
        "versions",
    )

    def __init__(self, sample: torch.Tensor, count: torch.Tensor, cap: torch.Tensor) -> None:
        self.held = int(count)
        self.size = sample.numel()
        self.low: list[float] = []
        self.high: list[float] = []
        # zeros of each sign held: with both, which zero the median is is nanmedian's choice
        self.negative_zeros = 0
        self.positive_zeros = 0
        for value in sample.reshape(-1)[: self.held].tolist():
            self.push(value)
        self.cap = float(cap)
        self.sample, self.count, self.cap_tensor = sample, count, cap
        self.sample_np = sample.detach().view(-1).numpy()
        self.count_np = count.detach().numpy()
        self.versions = (sample._version, count._version, cap._version)

    def current(self, buffers: dict[str, Any]) -> bool:
        """Whether a transform's ``buffers`` hold the sample, count and cap it was read
        from, changed only through it."""
        sample, count, cap = self.sample, self.count, self.cap_tensor
        return (
            buffers["cap_sample"] is sample
            and buffers["cap_sample_count"] is count
            and buffers["step_reward_cap"] is cap
            and (sample._version, count._version, cap._version) == self.versions
        )

    def write(self, value: float) -> None:
        """Writes a finite non-terminal ``value`` to the sample's next slot (the caller
        checked that there is one) and the cap, where the new median changes it (at
        least 0, :func:`sample_median`'s median, bit for bit)."""
        held = self.held
        self.sample_np[held] = value
        self.held = held = held + 1
        self.count_np[()] = held
        self.push(value)
        self._write_cap()

    def write_many(self, values: list[float]) -> None:
        """:meth:`write` of finite non-terminal ``values`` in order, as many as the sample
        has room for, and the cap once, from the median after the last (what the tensor
        ops write for the same values)."""
        held = self.held
        values = values[: self.size - held]
        if not values:
            return
        end = held + len(values)
        self.sample_np[held:end] = values
        self.held = end
        self.count_np[()] = end
        for value in values:
            self.push(value)
        self._write_cap()

    def _write_cap(self) -> None:
        """Writes the cap from the heaps' median, where it changes."""
        median = -self.low[0]
        if median == 0.0 and self.negative_zeros and self.positive_zeros:
            # which zero nanmedian returns among equal middle values: its own choice
            median = float(sample_median(self.sample, self.count))
        new = 0.0 if median < 0.0 else median  # clamp_min(0.0) keeps -0.0
        cap = self.cap
        if new != cap or math.copysign(1.0, new) != math.copysign(1.0, cap):
            self.cap_tensor.fill_(new)
            self.cap = new
            self.versions = (self.sample._version, self.count._version, self.cap_tensor._version)

    def push(self, value: float) -> None:
        """Adds ``value`` to the heaps, the lower half kept as large as the upper or one
        larger: its top is then the lower of the two middle values."""
        if value == 0.0:
            if math.copysign(1.0, value) < 0.0:
                self.negative_zeros += 1
            else:
                self.positive_zeros += 1
        low, high = self.low, self.high
        if low and value > -low[0]:
            heapq.heappush(high, value)
        else:
            heapq.heappush(low, -value)
        if len(low) > len(high) + 1:
            heapq.heappush(high, -heapq.heappop(low))
        elif len(high) > len(low):
            heapq.heappush(low, -heapq.heappop(high))
