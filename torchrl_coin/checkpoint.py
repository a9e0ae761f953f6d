"""Checkpoints that are written atomically and loaded without executing pickled code.

``save_checkpoint`` writes through a temporary file in the same folder, fsyncs
it and renames it over the target, so a reader (or a run killed with SIGKILL
mid-write) never sees a half-written checkpoint. ``load_checkpoint`` uses
``torch.load(weights_only=True)``: tensors, numbers, strings, lists and dicts
only, no arbitrary objects.

Examples:
    >>> import tempfile, torch
    >>> from pathlib import Path
    >>> path = Path(tempfile.mkdtemp()) / "run.ckpt"
    >>> _ = save_checkpoint(path, {"frames": 10, "offset": torch.tensor(0.3)})
    >>> load_checkpoint(path)["frames"]
    10
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from torchrl_coin.results import atomic_write

__all__ = ["CheckpointError", "load_checkpoint", "save_checkpoint"]


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable or not one of ours."""


FORMAT = "torchrl-coin-checkpoint-v1"


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any]) -> Path:
    """Atomically writes ``state`` (plain data and tensors) to ``path``."""
    return atomic_write(
        path, lambda fh: torch.save({"format": FORMAT, "state": state}, fh), binary=True
    )


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Loads a checkpoint written by :func:`save_checkpoint` (``weights_only=True``)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {str(path)!r}; start without --resume first.")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:
        raise CheckpointError(
            f"cannot read checkpoint {str(path)!r} ({type(err).__name__}: {err}); it is not a "
            "torchrl-coin checkpoint or it is damaged."
        ) from err
    if not isinstance(blob, dict) or blob.get("format") != FORMAT:
        raise CheckpointError(f"{str(path)!r} is not a torchrl-coin checkpoint ({FORMAT}).")
    return blob["state"]
