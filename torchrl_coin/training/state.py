"""What a checkpoint of the DQN recipe holds, and the check that it belongs to a run."""

from __future__ import annotations

import os
from typing import Any

from torchrl_coin.checkpoint import CheckpointError, load_checkpoint
from torchrl_coin.training._settings_history import upgrade_settings
from torchrl_coin.training.buffer import load_replay_state, replay_state
from torchrl_coin.training.config import DQNConfig, config_dict

__all__ = ["RunParts", "load_resume_state"]


class RunParts:
    """The stateful pieces of a run, saved and restored together."""

    def __init__(self, loss, optim, rb, coin, explore, offset, norm, stored_keys=None) -> None:
        self.loss, self.optim, self.rb = loss, optim, rb
        self.coin, self.explore, self.offset, self.norm = coin, explore, offset, norm
        self.stored_keys = stored_keys

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "loss": self.loss.state_dict(),
            "optim": self.optim.state_dict(),
            "replay_buffer": replay_state(self.rb),
        }
        for name in ("coin", "explore", "offset", "norm"):
            part = getattr(self, name)
            if part is not None:
                out[name] = part.state_dict()
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        self.optim.load_state_dict(state["optim"])
        load_replay_state(self.rb, state["replay_buffer"], self.stored_keys)
        for name in ("offset", "norm", "explore", "coin"):
            part = getattr(self, name)
            if part is not None:
                if name not in state:
                    raise CheckpointError(f"checkpoint has no state for {name!r}.")
                part.load_state_dict(state[name])


def load_resume_state(path: str | os.PathLike, config: DQNConfig) -> dict[str, Any]:
    """Reads a checkpoint and checks that it belongs to a run of ``config``."""
    state = load_checkpoint(path)
    mine, theirs = config_dict(config), state.get("config", {})
    # settings added or renamed since the checkpoint was written, as the run had them then
    theirs = upgrade_settings(theirs)
    diff = sorted(
        k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k) and k != "extra"
    )
    if diff:
        shown = ", ".join(
            f"{k}: {theirs.get(k)!r} in the checkpoint, {mine.get(k)!r} now" for k in diff[:4]
        )
        raise CheckpointError(
            f"checkpoint {str(path)!r} was written by a run with other settings ({shown}); "
            "resume with the same settings, or start a new run without --resume."
        )
    return state
