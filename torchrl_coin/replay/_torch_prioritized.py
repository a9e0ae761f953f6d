"""A pure-torch prioritized replay sampler: the fallback where TorchRL's C++ trees do not load.

Private: :func:`torchrl_coin.replay.prioritized_sampler` returns TorchRL's
``PrioritizedSampler`` wherever its extension loads, and this one elsewhere.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import (  # type: ignore[import-untyped]
    PrioritizedSampler,
    Sampler,
)
from torchrl.data.replay_buffers.storages import Storage  # type: ignore[import-untyped]

from torchrl_coin.replay._block_sums import BlockSums
from torchrl_coin.replay._prioritized_state import PrioritizedState
from torchrl_coin.replay._priority_checks import (
    check_nonnegative_number,
    check_sampler_args,
    checked_update,
    flat_index,
)

__all__ = ["TorchPrioritizedSampler"]


class TorchPrioritizedSampler(PrioritizedState, Sampler):
    r"""Proportional prioritized replay (Schaul et al., 2015) in plain torch.

    A drop-in for TorchRL's :class:`~torchrl.data.PrioritizedSampler` where
    TorchRL's C++ segment trees (``torchrl._torchrl``) do not load, e.g. a
    TorchRL wheel built against another torch. Same constructor arguments and
    semantics, as far as they matter for a CPU buffer:

    * an item ``i`` with raw priority :math:`p_i` is drawn with probability
      :math:`P(i) = (p_i + \epsilon)^\alpha / \sum_j (p_j + \epsilon)^\alpha`,
      over the filled part of the storage;
    * new items get the largest priority seen so far (since construction, or
      among the stored items with ``max_priority_within_buffer=True``); before
      any priority is set that is ``1.0``. TorchRL's writers call
      :meth:`mark_update` on every write, which is where that happens;
    * importance weights are normalised as TorchRL does, by the largest weight
      over the *whole* filled buffer (not the batch):
      :math:`w_i = (N P(i))^{-\beta} / \max_j (N P(j))^{-\beta}
      = ((p_i + \epsilon)^\alpha / \min_j (p_j + \epsilon)^\alpha)^{-\beta}`,
      so the rarest-drawn item has weight 1 and the others less;
    * :meth:`sample` returns ``(index, {"priority_weight": w})``: the key that
      TorchRL's samplers write and that ``DQNLoss`` reads (its
      ``tensor_keys.priority_weight``). A ``TensorDictReplayBuffer`` puts both
      ``"index"`` and ``"priority_weight"`` into the sampled tensordict.

    Differences from TorchRL's sampler: raw priorities are stored next to the
    ``(p + eps) ** alpha`` values, so changing :attr:`alpha` (e.g. with a
    ``ParameterScheduler``) is exact, also away from ``alpha=0``;
    ``max_priority_within_buffer=True`` tracks the exact maximum of the stored
    priorities; invalid priorities (NaN, infinite, negative) and out-of-range
    indices raise before any state changes; the global torch RNG is used when no
    generator is given (TorchRL's CPU sampler uses ``np.random``).

    The class is registered as a virtual subclass of TorchRL's
    ``PrioritizedSampler`` (``PrioritizedSampler.register``), because
    ``TensorDictReplayBuffer.update_tensordict_priority`` silently does nothing
    for samplers that are not ``PrioritizedSampler`` instances.

    Cost: priorities are kept in two levels, blocks of about ``sqrt(N / 32)``
    items with each block's sum and minimum refreshed on every write, so a
    sample of ``B`` items costs ``O(N / block + B * block)`` and an update of
    ``k`` items ``O(k * block)``, instead of the ``O(N)`` of a cumulative sum over
    the whole buffer. The constant is torch's per-operation overhead (some 25 small
    operations per call), so the cost stays about flat as the buffer grows.

    Args:
        max_capacity (int): capacity of the storage (its total number of items).
        alpha (float): priority exponent, ``>= 0`` (``0``: uniform sampling).
        beta (float): importance-sampling exponent, ``>= 0`` (``0``: all weights 1).
        eps (float, optional): added to every priority before the exponent.
            Defaults to ``1e-8``.
        dtype (torch.dtype, optional): ``torch.float32`` or ``torch.float64`` for
            the stored priorities and the weights. Defaults to ``torch.float``.
        reduction (str, optional): how a ``TensorDictReplayBuffer`` reduces a
            multi-element priority per item: ``"max"``, ``"min"``, ``"median"``
            or ``"mean"``. Defaults to ``"max"``.
        max_priority_within_buffer (bool, optional): new items get the largest
            priority among the stored items (``True``) instead of the largest
            ever seen (``False``, default).
        device (torch.device or str, optional): where the priorities live and
            the sampled indices are returned. Defaults to CPU.
        generator (torch.Generator, optional): the generator for sampling. Without
            one, the replay buffer's generator (``ReplayBuffer(generator=...)``)
            is used if it has one, else the global torch RNG.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_coin.replay._torch_prioritized import TorchPrioritizedSampler
        >>> sampler = TorchPrioritizedSampler(max_capacity=4, alpha=1.0, beta=1.0, eps=0.0)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(4), sampler=sampler,
        ...                             batch_size=2, priority_key="td_error")
        >>> _ = rb.extend(TensorDict(obs=torch.arange(4.0), batch_size=[4]))
        >>> sampler.priorities  # new items get the max priority, 1.0 at first
        tensor([1., 1., 1., 1.])
        >>> rb.update_priority(torch.tensor([0, 1, 2, 3]), torch.tensor([1.0, 2.0, 3.0, 4.0]))
        >>> _ = torch.manual_seed(0)
        >>> sample = rb.sample()
        >>> sorted(sample.keys())
        ['index', 'obs', 'priority_weight']
        >>> p = sampler.priorities[sample["index"]]  # weight = (p_i / min_j p_j) ** -beta
        >>> torch.allclose(sample["priority_weight"], 1.0 / p)
        True
        >>> sample["td_error"] = torch.tensor([0.5, 0.5])  # e.g. written by DQNLoss
        >>> rb.update_tensordict_priority(sample)
        >>> sampler.priorities[sample["index"]]
        tensor([0.5000, 0.5000])
    """

    def __init__(
        self,
        max_capacity: int,
        alpha: float,
        beta: float,
        eps: float = 1e-8,
        dtype: torch.dtype = torch.float,
        reduction: str = "max",
        max_priority_within_buffer: bool = False,
        device: torch.device | str | None = None,
        *,
        generator: torch.Generator | None = None,
    ) -> None:
        check_sampler_args(max_capacity, dtype, reduction, generator)
        self._max_capacity = max_capacity
        self._alpha = check_nonnegative_number("alpha", alpha)
        self._beta = check_nonnegative_number("beta", beta)
        self._eps = check_nonnegative_number("eps", eps)
        self.dtype = dtype
        self.reduction = reduction
        self._max_priority_within_buffer = bool(max_priority_within_buffer)
        self._device = torch.device(device) if device is not None else torch.device("cpu")
        self._generator = generator
        self._raw = torch.zeros(max_capacity, dtype=dtype, device=self._device)
        # two levels: (p + eps) ** alpha per item, in blocks of about sqrt(capacity / 32)
        # items, with each block's sum and min kept up to date on every write
        self._sums = BlockSums(max_capacity, dtype, self._device)
        self._written = torch.zeros(max_capacity, dtype=torch.bool, device=self._device)
        # largest raw priority (ever, or stored: see max_priority_within_buffer);
        # None: none yet (or, within the buffer, to be recomputed)
        self._max_priority: float | None = None
        self._max_index: int | None = None

    # ------------------------------------------------------------ properties
    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(max_capacity={self._max_capacity}, alpha={self._alpha}, "
            f"beta={self._beta}, eps={self._eps}, reduction={self.reduction})"
        )

    @property
    def max_size(self) -> int:
        return self._max_capacity

    @property
    def device(self) -> torch.device:
        return self._device

    @property
    def alpha(self) -> float:
        """The priority exponent; setting it re-derives every stored value exactly."""
        return self._alpha

    @alpha.setter
    def alpha(self, value: float) -> None:
        value = check_nonnegative_number("alpha", value)
        if value != self._alpha:
            self._alpha = value
            self._recompute_values()

    @property
    def beta(self) -> float:
        """The importance-sampling exponent (may be annealed by a ``ParameterScheduler``)."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        self._beta = check_nonnegative_number("beta", value)

    @property
    def eps(self) -> float:
        return self._eps

    @property
    def priorities(self) -> torch.Tensor:
        """A copy of the raw priorities, ``[max_capacity]``; NaN where none was ever set."""
        out = self._raw.clone()
        out[~self._written] = math.nan
        return out

    @property
    def default_priority(self) -> float:
        """The raw priority a new item gets (``1.0`` before any priority was set)."""
        return self._default_priority()

    def _default_priority(self, exclude: torch.Tensor | None = None) -> float:
        if not self._max_priority_within_buffer:
            return 1.0 if self._max_priority is None else self._max_priority
        cached = self._max_index is not None and (
            exclude is None or not bool((exclude == self._max_index).any())
        )
        if cached and self._max_priority is not None:
            return self._max_priority
        mask = self._written.clone()
        if exclude is not None:
            mask[exclude] = False
        if not bool(mask.any()):
            return 1.0
        masked = torch.where(mask, self._raw, torch.full_like(self._raw, -math.inf))
        value, index = masked.max(0)
        # also with exclusions: the excluded slots are about to get this very value
        self._max_priority, self._max_index = float(value), int(index)
        return float(value)

    def _rng_for_sampling(self) -> torch.Generator | None:
        return self._generator if self._generator is not None else self._rng

    # -------------------------------------------------------------- internals
    def _transform(self, raw: torch.Tensor) -> torch.Tensor:
        return (raw + self._eps).pow(self._alpha)

    def _recompute_values(self) -> None:
        values = torch.where(self._written, self._transform(self._raw), torch.zeros_like(self._raw))
        self._sums.set_all(values)

    # -------------------------------------------------------------- sampling
    def sample(self, storage: Storage, batch_size: int) -> tuple[Any, dict[str, torch.Tensor]]:
        n = len(storage)
        if n == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        if n > self._max_capacity:
            raise RuntimeError(
                f"TorchPrioritizedSampler: the storage holds {n} items but max_capacity is "
                f"{self._max_capacity}; build the sampler with the storage's capacity."
            )
        sums, cdf, p_min = self._sums.masses(n)
        if not bool(cdf[-1] > 0):
            raise RuntimeError(
                "TorchPrioritizedSampler: no stored item has a positive priority; write "
                "through a TorchRL writer (it calls mark_update) or call update_priority."
            )
        u = torch.rand(
            batch_size, dtype=torch.float64, device=self._device, generator=self._rng_for_sampling()
        )
        flat = self._sums.search(u, n, sums, cdf)
        weight = (self._sums.values[flat] / p_min).pow(-self._beta)
        if storage.ndim > 1:
            return torch.unravel_index(flat, tuple(storage.shape)), {"priority_weight": weight}
        return flat, {"priority_weight": weight}

    # ------------------------------------------------------------ priorities
    @torch.no_grad()
    def update_priority(
        self,
        index: int | torch.Tensor | tuple[torch.Tensor, ...],
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Sets the raw priority of the items at ``index``.

        Args:
            index (int, tensor or tuple of tensors): flat storage positions, or
                coordinates ``[..., storage.ndim]`` (then ``storage`` is needed).
                Negative entries are skipped, as in TorchRL (its ``MaxValueWriter``
                marks items it did not write with ``-1``).
            priority (float or tensor): one value for all, or one per index
                (any shape with that many elements, e.g. ``[B]`` or ``[B, 1]``).

        Keyword Args:
            storage (Storage, optional): maps multi-dimensional indices to positions.

        Raises:
            ValueError: a priority that is NaN, infinite or negative, a priority
                count that does not match the index count, or a non-integer index.
            IndexError: an index outside ``[0, max_capacity)``.
            On any error the sampler's state is unchanged.
        """
        self._set_priorities(flat_index(index, storage, self._device), priority)

    def _set_priorities(self, flat: torch.Tensor, priority: float | torch.Tensor) -> None:
        """Checks everything first, then writes: a failed call changes nothing."""
        checked = checked_update(
            flat, priority, max_capacity=self._max_capacity, device=self._device
        )
        if checked is None:
            return
        flat, prio = checked
        # every check passed: now change the state
        top, arg = prio.max(0)
        new_max, new_index = float(top), int(flat[arg])
        if self._max_priority_within_buffer:
            if self._max_index is not None and bool((flat == self._max_index).any()):
                self._max_priority, self._max_index = None, None  # recomputed when needed
            elif self._max_priority is not None and new_max >= self._max_priority:
                self._max_priority, self._max_index = new_max, new_index
        elif self._max_priority is None or new_max > self._max_priority:
            self._max_priority, self._max_index = new_max, new_index
        raw = prio.to(self.dtype)
        values = self._transform(raw)
        self._raw[flat] = raw
        self._sums.set(flat, values)
        self._written[flat] = True

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        """Gives the written items the current max priority (TorchRL's writers call it)."""
        flat = flat_index(index, storage, self._device)
        exclude = flat[(flat >= 0) & (flat < self._max_capacity)]
        self._set_priorities(flat, self._default_priority(exclude=exclude))

    def _fill_unwritten(self, index: Any) -> None:
        index = torch.as_tensor(index, device=self._device)
        if index.ndim > 1 or index.dtype.is_floating_point or index.dtype == torch.bool:
            return  # coordinates without the storage's shape: mark_update handles those
        index = index.long().reshape(-1)
        index = index[(index >= 0) & (index < self._max_capacity)]
        index = index[~self._written[index]]
        if index.numel():
            self._set_priorities(index, self._default_priority())

    def add(self, index: int | torch.Tensor) -> None:
        """Items that still have no priority get the max priority (normally
        :meth:`mark_update`, called by the writer first, already gave it)."""
        super().add(index)
        if not isinstance(index, tuple):
            self._fill_unwritten(index)

    def extend(self, index: torch.Tensor | tuple) -> None:
        """As :meth:`add`, for several items."""
        super().extend(index)
        if not isinstance(index, tuple):
            self._fill_unwritten(index)


# TensorDictReplayBuffer.update_tensordict_priority (and TorchRL's replay-buffer trainer
# hook) check ``isinstance(sampler, PrioritizedSampler)``; this makes that check hold
# without inheriting the C++-tree implementation.
PrioritizedSampler.register(TorchPrioritizedSampler)
