"""What the DQN recipe writes to a TorchRL logger, side by side at the env step.

* ``train/episode_return`` at the env step each episode ended;
* ``train/loss`` (and the loss's other ``loss_*`` terms), averaged over every
  ``log_every`` gradient updates;
* the controller's state from ``metrics()`` (dual-COIN: ``coin/offset``,
  ``coin/iterations``, ``coin/dispersion``, ``coin/last_bonus``, ...), finite values
  only, at the same steps as the losses and once at the end of the run.

Any TorchRL :class:`~torchrl.record.loggers.Logger` works (``CSVLogger``,
``TensorboardLogger``, ``WandbLogger``, ``MLFlowLogger``): only ``log_scalar`` is called.
"""

from __future__ import annotations

import math
from typing import Any

import torch

__all__ = ["RunLog"]


class RunLog:
    """Feeds a TorchRL logger from the loop (see the module docstring).

    Args:
        logger: a TorchRL logger (anything with ``log_scalar(name, value, step)``).

    Keyword Args:
        log_every: gradient updates averaged into one loss point (``>= 1``).
        controller: the strategy's controller, logged through its ``metrics()``.

    Examples:
        >>> import tempfile
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.record.loggers import CSVLogger
        >>> logger = CSVLogger("run", log_dir=tempfile.mkdtemp())
        >>> log = RunLog(logger, log_every=2)
        >>> log.episode(10, 12.0)
        >>> for v in (1.0, 3.0):
        ...     log.update(TensorDict(loss=torch.tensor(v)), step=20)
        >>> logger.experiment.scalars["train/loss"], logger.experiment.scalars["train/episode_return"]
        ([(20, 2.0)], [(10, 12.0)])
    """

    def __init__(self, logger: Any, *, log_every: int = 100, controller: Any = None) -> None:
        if isinstance(log_every, bool) or not isinstance(log_every, int) or log_every < 1:
            raise ValueError(f"RunLog: log_every must be an integer >= 1, got {log_every!r}.")
        self.logger = logger
        self.log_every = log_every
        self.controller = controller
        self._sums: dict[str, torch.Tensor] = {}
        self._count = 0

    def episode(self, step: int, episode_return: float) -> None:
        """An episode ended at env step ``step``."""
        self.logger.log_scalar("train/episode_return", float(episode_return), step=step)

    def update(self, loss_td, step: int) -> None:
        """One gradient update's loss terms (a tensordict of ``loss*`` scalars)."""
        for key in loss_td.keys():  # noqa: SIM118 (a TensorDict iterates its batch)
            if isinstance(key, str) and key.startswith("loss"):
                value = loss_td.get(key).detach()
                prev = self._sums.get(key)
                self._sums[key] = value if prev is None else prev + value
        self._count += 1
        if self._count >= self.log_every:
            self.flush(step)

    def flush(self, step: int) -> None:
        """Writes the averaged losses and the controller's state at env step ``step``."""
        if self._count:
            for key, total in self._sums.items():
                value = float(total) / self._count
                if math.isfinite(value):
                    self.logger.log_scalar(f"train/{key}", value, step=step)
            self._sums, self._count = {}, 0
        metrics = getattr(self.controller, "metrics", None)
        if metrics is not None:
            for name, value in metrics().items():
                if math.isfinite(value):
                    self.logger.log_scalar(name, float(value), step=step)
