""":class:`~torchrl_coin.replay._torch_prioritized.TorchPrioritizedSampler`'s state:
emptying, ``state_dict`` and files on disk."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from torchrl_coin.replay._priority_checks import check_nonnegative_number

__all__ = ["PrioritizedState"]

_STATE_FILE = "torch_prioritized_sampler.pt"


class PrioritizedState:
    """:meth:`state_dict` and :meth:`load_state_dict`, :meth:`dumps` and :meth:`loads`
    (TorchRL's replay buffers call them on checkpointing), and ``_empty``.

    The state is the raw priorities and which items have one, the exponents and the
    max-priority cache; loading re-derives the block sums from them
    (``_recompute_values``). A mixin of
    :class:`~torchrl_coin.replay._torch_prioritized.TorchPrioritizedSampler`.

    Examples:
        >>> import tempfile
        >>> import torch
        >>> from torchrl_coin.replay._torch_prioritized import TorchPrioritizedSampler
        >>> sampler = TorchPrioritizedSampler(max_capacity=3, alpha=1.0, beta=0.5)
        >>> sampler.update_priority(torch.tensor([0, 2]), torch.tensor([2.0, 0.5]))
        >>> restored = TorchPrioritizedSampler(max_capacity=3, alpha=0.1, beta=0.1)
        >>> with tempfile.TemporaryDirectory() as folder:
        ...     sampler.dumps(folder)
        ...     restored.loads(folder)
        >>> restored.alpha, restored.priorities
        (1.0, tensor([2.0000,    nan, 0.5000]))
    """

    _STATE_SCHEMA_VERSION: int = 1

    # set by the sampler this mixes into
    if TYPE_CHECKING:
        from torchrl_coin.replay._block_sums import BlockSums

        _raw: torch.Tensor
        _sums: BlockSums
        _written: torch.Tensor
        _max_capacity: int
        _alpha: float
        _beta: float
        _eps: float
        _device: torch.device
        dtype: torch.dtype
        _max_priority: float | None
        _max_index: int | None

        def _recompute_values(self) -> None: ...

    def _empty(self) -> None:
        self._raw.zero_()
        self._sums.clear()
        self._written.zero_()
        self._max_priority, self._max_index = None, None

    def state_dict(self) -> dict[str, Any]:
        return {
            "_schema_version": self._STATE_SCHEMA_VERSION,
            "_max_capacity": self._max_capacity,
            "_alpha": self._alpha,
            "_beta": self._beta,
            "_eps": self._eps,
            "_max_priority": self._max_priority,
            "_max_index": self._max_index,
            "_priorities": self._raw.detach().cpu().clone(),
            "_written": self._written.detach().cpu().clone(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        missing = {"_max_capacity", "_alpha", "_beta", "_eps", "_priorities", "_written"} - set(
            state_dict
        )
        if missing:
            raise ValueError(
                f"TorchPrioritizedSampler.load_state_dict: missing entries {sorted(missing)}."
            )
        if int(state_dict["_max_capacity"]) != self._max_capacity:
            raise ValueError(
                "TorchPrioritizedSampler.load_state_dict: the state is for max_capacity="
                f"{state_dict['_max_capacity']}, this sampler has {self._max_capacity}."
            )
        raw = torch.as_tensor(state_dict["_priorities"])
        written = torch.as_tensor(state_dict["_written"])
        if raw.shape != (self._max_capacity,) or written.shape != (self._max_capacity,):
            raise ValueError(
                "TorchPrioritizedSampler.load_state_dict: priorities of shape "
                f"{tuple(raw.shape)} and mask {tuple(written.shape)} do not match "
                f"max_capacity={self._max_capacity}."
            )
        written = written.to(device=self._device, dtype=torch.bool)
        raw = raw.to(device=self._device, dtype=self.dtype)
        if not bool(torch.isfinite(raw[written]).all()) or bool((raw[written] < 0).any()):
            raise ValueError(
                "TorchPrioritizedSampler.load_state_dict: stored priorities must be finite and >= 0."
            )
        alpha = check_nonnegative_number("alpha", state_dict["_alpha"])
        beta = check_nonnegative_number("beta", state_dict["_beta"])
        eps = check_nonnegative_number("eps", state_dict["_eps"])
        max_priority = state_dict.get("_max_priority")
        max_index = state_dict.get("_max_index")
        self._alpha, self._beta, self._eps = alpha, beta, eps
        self._raw.copy_(raw)
        self._written.copy_(written)
        self._max_priority = None if max_priority is None else float(max_priority)
        self._max_index = None if max_index is None else int(max_index)
        self._recompute_values()

    def dumps(self, path: str | Path) -> None:
        """Writes :meth:`state_dict` to ``path/torch_prioritized_sampler.pt`` (a folder)."""
        path = Path(path).absolute()
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / _STATE_FILE)

    def loads(self, path: str | Path) -> None:
        """Reads what :meth:`dumps` wrote (``torch.load(weights_only=True)``)."""
        path = Path(path).absolute()
        self.load_state_dict(torch.load(path / _STATE_FILE, weights_only=True))
