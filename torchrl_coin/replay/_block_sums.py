"""A two-level index of sampling masses: per-item values in blocks, each block's sum and minimum.

Private: the priority index of :class:`~torchrl_coin.replay._torch_prioritized.TorchPrioritizedSampler`.
A draw of ``B`` items over the first ``n`` costs ``O(n / block + B * block)`` and a write
of ``k`` items ``O(k * block)``, instead of the ``O(n)`` of a cumulative sum over all items.
"""

from __future__ import annotations

import math
from typing import cast

import torch

__all__ = ["BlockSums", "block_size"]


def block_size(capacity: int) -> int:
    """A power of two near ``sqrt(capacity / 32)`` (at least 4).

    A sample of ``B`` items costs ``O(N / block + B * block)`` and an update of ``k``
    items ``O(k * block)``; with ``B = k = 32`` the sum is smallest near that block size.

    Examples:
        >>> [block_size(n) for n in (23, 10_000, 100_000, 1_000_000)]
        [4, 16, 64, 128]
    """
    return 2 ** max(2, round(math.log2(math.sqrt(capacity / 32))))


class BlockSums:
    """Non-negative masses of ``capacity`` items, in blocks of :func:`block_size` items.

    Every write refreshes the sums (float64) and minima of the blocks it touches, so
    :meth:`masses` and :meth:`search` only scan blocks and the rows of the drawn blocks.
    The minimum is over the items of positive mass (``inf`` where there is none).

    Args:
        capacity (int): number of items.
        dtype (torch.dtype): dtype of the per-item values.
        device (torch.device): where the values live.

    Examples:
        >>> import torch
        >>> sums = BlockSums(10, torch.float32, torch.device("cpu"))
        >>> sums.block, sums.block_sum.shape
        (4, torch.Size([3]))
        >>> sums.set(torch.tensor([0, 5, 9]), torch.tensor([1.0, 3.0, 0.0]))
        >>> block_masses, cdf, p_min = sums.masses(10)
        >>> block_masses.tolist(), float(p_min)
        ([1.0, 3.0, 0.0], 1.0)
        >>> sums.search(torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64), 10, block_masses, cdf)
        tensor([0, 5, 5])
    """

    def __init__(self, capacity: int, dtype: torch.dtype, device: torch.device) -> None:
        self.capacity = capacity
        self.block = block_size(capacity)
        num_blocks = -(-capacity // self.block)
        padded = num_blocks * self.block
        self.values = torch.zeros(padded, dtype=dtype, device=device)
        self.min_values = torch.full((padded,), math.inf, dtype=dtype, device=device)
        self.block_sum = torch.zeros(num_blocks, dtype=torch.float64, device=device)
        self.block_min = torch.full((num_blocks,), math.inf, dtype=dtype, device=device)

    def set(self, flat: torch.Tensor, values: torch.Tensor) -> None:
        """Writes ``values`` at the distinct positions ``flat`` and refreshes their blocks."""
        self.values[flat] = values
        self.min_values[flat] = values.masked_fill(values == 0, math.inf)
        self.refresh(flat)

    def set_all(self, values: torch.Tensor) -> None:
        """Writes all ``capacity`` values and refreshes every block."""
        cap = self.capacity
        self.values[:cap] = values
        self.min_values[:cap] = values.masked_fill(values == 0, math.inf)
        self.refresh(None)

    def clear(self) -> None:
        """Every mass back to 0."""
        self.values.zero_()
        self.min_values.fill_(math.inf)
        self.block_sum.zero_()
        self.block_min.fill_(math.inf)

    def refresh(self, flat: torch.Tensor | None) -> None:
        """Recomputes the sums and mins of the blocks holding ``flat`` (all blocks: ``None``)."""
        values = self.values.view(-1, self.block)
        mins = self.min_values.view(-1, self.block)
        if flat is None:
            self.block_sum.copy_(values.sum(1, dtype=torch.float64))
            self.block_min.copy_(mins.amin(1))
            return
        blocks = torch.unique(flat // self.block)
        self.block_sum[blocks] = values[blocks].sum(1, dtype=torch.float64)
        self.block_min[blocks] = mins[blocks].amin(1)

    def masses(self, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(sums, cdf, p_min)`` over the first ``n`` items (``1 <= n <= capacity``).

        ``sums`` is the mass per block (whole blocks, then the partial one), ``cdf`` its
        cumulative sum and ``p_min`` the smallest positive value among those items.
        """
        block = self.block
        full, rest = divmod(n, block)
        sums = self.block_sum[:full]
        p_min = self.block_min[:full].amin() if full else None
        if rest:
            tail = self.values[full * block : n]
            sums = torch.cat([sums, tail.sum(0, dtype=torch.float64).reshape(1)])
            tail_min = self.min_values[full * block : n].amin()
            p_min = tail_min if p_min is None else torch.minimum(p_min, tail_min)
        return sums, torch.cumsum(sums, 0), cast(torch.Tensor, p_min)  # set: 1 <= n

    def search(
        self, u: torch.Tensor, n: int, sums: torch.Tensor, cdf: torch.Tensor
    ) -> torch.Tensor:
        """Positions among the first ``n`` items of uniforms ``u`` in ``[0, 1)`` (float64).

        Each lands on an item of positive mass, with probability proportional to its
        mass; ``sums`` and ``cdf`` are those of :meth:`masses` (``cdf[-1] > 0``).
        """
        block = self.block
        full, rest = divmod(n, block)
        total = cdf[-1]
        zero = torch.zeros((), dtype=torch.float64, device=u.device)
        # u < total strictly, so a right-sided search lands on a block of positive mass ...
        u = torch.minimum(u * total, torch.nextafter(total, zero))
        b = torch.searchsorted(cdf, u, right=True).clamp_max_(cdf.numel() - 1)
        # ... then on an item of positive mass inside it (items past n count as 0)
        rows = self.values.view(-1, block)[b].to(torch.float64)
        if rest and bool((b == full).any()):
            cols = torch.arange(block, device=u.device)
            rows = rows.masked_fill(b.unsqueeze(1) * block + cols >= n, 0.0)
        rows = rows.cumsum(1)
        r = (u - (cdf[b] - sums[b])).clamp_min_(0.0)
        r = torch.minimum(r, torch.nextafter(rows[:, -1], zero))
        j = torch.searchsorted(rows, r.unsqueeze(1), right=True).squeeze(1)
        return b * block + j.clamp_max_(block - 1)
