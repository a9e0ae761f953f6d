""":class:`~torchrl_coin.DualCOIN`'s metrics for loggers and its checkpoint state."""

from __future__ import annotations

import math
from typing import Any

import torch

from torchrl_coin.coin._dual_attributes import DualAttributes

__all__ = ["DualState"]


class DualState(DualAttributes):
    """:meth:`metrics` and :meth:`log` for loggers; :meth:`state_dict` and
    :meth:`load_state_dict` for checkpoints (TorchRL's ``Trainer`` saves them through
    ``register_module``).

    A mixin of :class:`~torchrl_coin.DualCOIN`.
    """

    def metrics(self) -> dict[str, float]:
        """State for loggers: ``{"coin/offset", "coin/last_bonus", "coin/iterations", ...}``.

        Every value is a float, so ``logger.log_scalar(name, value, step)`` takes it.
        """
        out = {
            "coin/offset": self.offset,
            "coin/iterations": float(self.iterations),
            "coin/episodes": float(self.episodes),
            "coin/updates": float(self.updates),
        }
        if self._tracks_scale:
            out["coin/value_scale"] = self.scale.value_scale(self.gamma, self.scale_basis)
        if self.iterations:
            out["coin/last_bonus"] = float(self.coin.last_bonus)
        if self.reward_offset.terminal == "absorbing":
            out["coin/absorbing_value"] = float(self.reward_offset.absorbing_value)
        if self.reward_offset.terminal == "capped":
            out["coin/step_reward_cap"] = float(self.reward_offset.step_reward_cap)
        for k, v in self.optimism.last.items():
            out[f"coin/{k}"] = float(v)
        for k, v in self.trigger.metrics().items():
            out[f"coin/{k}"] = float(v)
        return {k: v for k, v in out.items() if math.isfinite(v)}

    def log(self, logger: Any, step: int | None = None) -> None:
        """Writes :meth:`metrics` to a TorchRL logger (``logger.log_scalar``)."""
        for name, value in self.metrics().items():
            if math.isfinite(value):
                logger.log_scalar(name, value, step=step if step is not None else self.frames)

    def state_dict(self) -> dict[str, Any]:
        """The controller's state: the offset it sets, trigger and bonus state, counters,
        observed scale, probe set and recent window, history and generator.

        The statistics of the :class:`~torchrl_coin.RewardOffset` (its cap, median
        sample, ending floor, absorbing value, charge base) are the transform's own: they
        are in its ``state_dict()``, so in the replay buffer's (``ReplayBuffer.state_dict()``
        holds its transforms'). This state and the buffer's restore a run that continues
        bit for bit."""
        return {
            "offset": self.reward_offset.offset.detach().cpu().clone(),
            "coin": self.coin.state_dict(),
            "frames": self.frames,
            "episodes": self.episodes,
            "scale": self.scale.state_dict(),
            "updates": self.updates,
            "initialised": self.initialised,
            "probe": self.probe.state_dict(),
            "optimism": self.optimism.state_dict(),
            "next_check": self._next_check,
            "history": [list(h) for h in self.history],
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`; a non-finite or non-scalar offset raises before any
        state changes. A checkpoint written when this state copied the transform's
        ``absorbing_value`` and ``step_reward_cap`` still loads them."""
        offset = state_dict.get("offset")
        if offset is not None:
            offset = torch.as_tensor(offset, dtype=torch.float32)
            if offset.ndim != 0 or not torch.isfinite(offset):
                raise ValueError(
                    f"DualCOIN.load_state_dict: 'offset' must be a finite scalar, got {offset!r}."
                )
        self.coin.load_state_dict(state_dict.get("coin", {}))
        self.frames = int(state_dict.get("frames", 0))
        self.episodes = int(state_dict.get("episodes", 0))
        scale = state_dict.get("scale")
        if scale is None:  # checkpoints from before the RewardScale tracker
            scale = {"max_abs_reward": state_dict.get("reward_scale", 0.0)}
        self.scale.load_state_dict(scale)
        self.updates = int(state_dict.get("updates", 0))
        self.initialised = bool(state_dict.get("initialised", True))
        self._next_check = int(state_dict.get("next_check", 0))
        self.probe.load_state_dict(state_dict.get("probe"))
        self.optimism.load_state_dict(state_dict.get("optimism"))
        for name in ("absorbing_value", "step_reward_cap"):  # older checkpoints held copies
            if state_dict.get(name) is not None:
                with torch.no_grad():
                    getattr(self.reward_offset, name).copy_(torch.as_tensor(state_dict[name]))
        self.history = [tuple(h) for h in state_dict.get("history", [])]
        gen = state_dict.get("generator")
        if gen is not None:
            self.generator.set_state(gen)
        if offset is not None:
            self.target.load(offset)
