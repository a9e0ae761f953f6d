"""Flush-to-zero for float denormals, and why a DQN loop wants it.

Adam's moment estimates of weights whose gradient has become exactly zero (the
inputs of dead ReLU units, for example) decay geometrically (``exp_avg`` by 0.9
per step, ``exp_avg_sq`` by 0.999) and pass through the subnormal ("denormal")
float range on their way to zero. x86 CPUs compute on subnormals in microcode,
tens of times slower than on normal floats, so a long run's optimizer step slows down
as more of its state becomes subnormal (the measurements are in the package's
throughput benchmark, ``benchmarks/results/throughput/README.md``).

With flush-to-zero (``torch.set_flush_denormal(True)``: results that would be
subnormal become zero, and subnormal inputs read as zero) the step stays at the
fresh-state cost. The values it changes are below ``1.2e-38``; an Adam update
built from them is more than 20 orders of magnitude below one unit in the last
place of the weights, so the trained weights come out bit-identical (checked on
whole runs, see ``benchmarks/results/throughput/README.md``) — in principle a
flushed value could still change a last bit somewhere, so this is a speed
setting that keeps the algorithm, not a guarantee of identical bits.

``train_dqn`` turns it on for the duration of a run on its fast path
(``DQNConfig(fast=True)``, the default) and restores the previous mode afterwards.
In a hand-written TorchRL loop, wrap the loop in :func:`flush_denormals`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

__all__ = ["denormals_flushed", "flush_denormals"]

_SUBNORMAL = 1e-39  # below float32's smallest normal number (1.18e-38)


def denormals_flushed() -> bool:
    """Whether float32 subnormals are flushed to zero in this thread now.

    Examples:
        >>> from torchrl_coin.training import denormals_flushed, flush_denormals
        >>> with flush_denormals():
        ...     denormals_flushed()
        True
    """
    return float(torch.tensor(_SUBNORMAL, dtype=torch.float32).mul(1.0)) == 0.0


@contextlib.contextmanager
def flush_denormals(enabled: bool = True) -> Iterator[bool]:
    """Within the block, flush float subnormals to zero (``enabled=False``: don't).

    Sets ``torch.set_flush_denormal`` for the calling thread (the one torch runs its
    ops in with one intra-op thread, as the DQN loop does) and restores the mode it
    found on exit, also on an exception. Yields whether flushing is on (``False``
    on a CPU without the SSE3 flush-to-zero support).

    Examples:
        >>> import torch
        >>> from torchrl_coin.training import flush_denormals
        >>> tiny = torch.tensor(1e-39)
        >>> with flush_denormals():
        ...     float(tiny * 1.0)
        0.0
        >>> float(tiny * 1.0) > 0  # the mode found before the block is back
        True
    """
    before = denormals_flushed()
    try:
        on = torch.set_flush_denormal(enabled) and enabled
        yield on
    finally:
        torch.set_flush_denormal(before)
