"""Prioritized replay: TorchRL's ``PrioritizedSampler``, with a pure-torch fallback.

TorchRL's sampler keeps its priorities in C++ segment trees (``torchrl._torchrl``). Where
that extension does not load (a TorchRL wheel built against another torch),
:func:`prioritized_sampler` returns a pure-torch sampler with the same semantics instead,
and says so once with a ``RuntimeWarning``.

Examples:
    >>> import warnings
    >>> from torchrl_coin.replay import prioritized_sampler
    >>> with warnings.catch_warnings():
    ...     warnings.simplefilter("ignore")
    ...     sampler = prioritized_sampler(1000, alpha=0.6, beta=0.4)
    >>> from torchrl.data import PrioritizedSampler
    >>> isinstance(sampler, PrioritizedSampler)  # TorchRL's, or the registered fallback
    True
"""

from __future__ import annotations

import warnings
from typing import Any

from torchrl.data.replay_buffers.samplers import (  # type: ignore[import-untyped]
    PrioritizedSampler,
    Sampler,
)

__all__ = ["prioritized_sampler", "torchrl_sampler_available"]

_AVAILABLE: tuple[bool, str] | None = None
_WARNED = False


def torchrl_sampler_available() -> tuple[bool, str]:
    """``(True, "")`` if TorchRL's ``PrioritizedSampler`` can be built here, else
    ``(False, why)`` (checked once per process)."""
    global _AVAILABLE
    if _AVAILABLE is None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                PrioritizedSampler(2, alpha=0.5, beta=0.5)
            _AVAILABLE = (True, "")
        except (RuntimeError, ImportError, AttributeError) as err:
            _AVAILABLE = (False, f"{type(err).__name__}: {err}")
    return _AVAILABLE


def prioritized_sampler(max_capacity: int, alpha: float, beta: float, **kwargs: Any) -> Sampler:
    """Proportional prioritized replay: TorchRL's ``PrioritizedSampler(max_capacity,
    alpha, beta, **kwargs)`` where its C++ extension loads, else the pure-torch sampler
    of the same semantics (a ``RuntimeWarning`` says why, once).

    The two draw from different generators (TorchRL's CPU sampler uses ``np.random``,
    the fallback the torch RNG), so seeded runs differ between the two.
    """
    global _WARNED
    ok, why = torchrl_sampler_available()
    if ok:
        return PrioritizedSampler(max_capacity, alpha, beta, **kwargs)
    from torchrl_coin.replay._torch_prioritized import TorchPrioritizedSampler

    if not _WARNED:
        _WARNED = True
        warnings.warn(
            "TorchRL's PrioritizedSampler cannot be built here (its C++ extension "
            f"torchrl._torchrl does not load: {why}); using torchrl_coin's pure-torch "
            "sampler with the same semantics.",
            RuntimeWarning,
            stacklevel=2,
        )
    return TorchPrioritizedSampler(max_capacity, alpha, beta, **kwargs)
