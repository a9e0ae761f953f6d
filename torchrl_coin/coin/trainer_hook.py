"""How :class:`~torchrl_coin.DualCOIN` plugs into TorchRL's ``Trainer`` (a ``TrainerHookBase``)."""

from __future__ import annotations

import math
from typing import Any

from tensordict import TensorDictBase

from torchrl_coin._compat import TrainerHookBase

__all__ = ["TrainerHook"]


class TrainerHook(TrainerHookBase):
    """The trainer side of the controller: which trainer destinations call what.

    ``batch_process`` -> ``observe``; ``process_optim_batch`` -> ``observe_loss`` (after
    the loss has written its TD errors into the sub-batch); ``post_steps`` -> ``step``;
    ``pre_steps_log`` -> ``metrics``; and ``register_module``, so that the trainer's
    checkpoints hold the controller's state.
    """

    _pending_sample: TensorDictBase | None = None

    # ------------------------------------------------------------ Trainer
    def register(self, trainer: Any, name: str = "dual_coin") -> None:
        """Registers on a TorchRL ``Trainer``: ``batch_process`` (observe), ``process_optim_batch``
        (TD errors), ``post_steps`` (step), ``pre_steps_log`` (metrics), and the module (checkpoint)."""
        trainer.register_op("batch_process", self._trainer_observe)
        # every optimisation step is reported: updates are counted (the absorbing terminal
        # value, the scaled start, the converged trigger) and TD errors read
        trainer.register_op("process_optim_batch", self._trainer_optim_batch)
        trainer.register_op("post_steps", self._trainer_post_steps)
        trainer.register_op("pre_steps_log", self._trainer_log)
        trainer.register_module(name, self)

    def _trainer_observe(self, batch: TensorDictBase) -> TensorDictBase:
        self.observe(batch)
        return batch

    def _trainer_optim_batch(self, sub_batch: TensorDictBase) -> TensorDictBase:
        self._consume_pending()
        self._pending_sample = sub_batch
        return sub_batch

    def _consume_pending(self) -> None:
        # the loss writes "td_error" into the sub-batch after process_optim_batch
        if self._pending_sample is not None:
            self.observe_loss(self._pending_sample)
            self._pending_sample = None

    def _trainer_post_steps(self) -> None:
        self._consume_pending()
        self.step()

    def _trainer_log(self, batch: TensorDictBase) -> dict[str, Any]:
        out: dict[str, Any] = {k: v for k, v in self.metrics().items() if math.isfinite(v)}
        out["log_pbar"] = False
        return out
