"""Run results, written atomically (through a temporary file, fsynced and renamed over the
target, so a reader or a killed run never sees half a file): checkpoints, episode-return
CSVs and JSON summaries; and the one smoothing of learning curves."""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "atomic_write",
    "atomic_write_text",
    "read_episode_csv",
    "smooth",
    "write_episode_csv",
    "write_json",
]


def _file_mode() -> int:
    """The mode ``open()`` gives a new file: ``0o666`` less the process's umask."""
    umask = os.umask(0)  # reading the umask means setting it; put it straight back
    os.umask(umask)
    return 0o666 & ~umask


def atomic_write(
    path: str | os.PathLike, write: Callable[[IO[Any]], object], *, binary: bool = False
) -> Path:
    """Calls ``write(fh)`` on a temporary file next to ``path``, fsyncs it and renames it over
    ``path``: readers (and a run killed mid-write) never see a half-written file. The file
    gets the mode any file the user writes gets (``0o666`` less the umask, e.g. ``0o644``),
    not the private ``0o600`` of a temporary file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        fh: IO[Any] = os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")
        with fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Writes ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda fh: fh.write(text))


def write_episode_csv(
    path: str | os.PathLike,
    steps: Sequence[int],
    returns: Sequence[float],
    extra: Mapping[str, Sequence[Any]] | None = None,
    *,
    value_column: str = "episode_return",
) -> Path:
    """Writes ``env_step,<value_column>[,extra columns]`` rows atomically (``value_column``:
    ``episode_return`` for training episodes, e.g. ``eval_return`` for greedy evaluations)."""
    extra = dict(extra or {})
    for name, col in [("returns", returns), *extra.items()]:
        if len(col) != len(steps):
            raise ValueError(
                f"write_episode_csv: column {name!r} has {len(col)} rows, expected "
                f"{len(steps)} (one per env_step)."
            )
    import io

    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["env_step", value_column, *extra])
    for i, (s, r) in enumerate(zip(steps, returns)):
        writer.writerow([s, r, *(extra[k][i] for k in extra)])
    return atomic_write_text(path, buf.getvalue())


def read_episode_csv(
    path: str | os.PathLike, *, value_column: str = "episode_return"
) -> tuple[list[int], list[float]]:
    """Reads the ``env_step`` and ``value_column`` columns of a CSV written by
    :func:`write_episode_csv`."""
    steps, returns = [], []
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = {"env_step", value_column} - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f"read_episode_csv: {path} lacks the column(s) {sorted(missing)}.")
        for row in reader:
            steps.append(int(float(row["env_step"])))
            returns.append(float(row[value_column]))
    return steps, returns


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Writes ``obj`` as indented JSON atomically (NaN written as ``null``)."""

    def clean(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return atomic_write_text(path, json.dumps(clean(obj), indent=2, sort_keys=True) + "\n")


def smooth(values: Any, window: int = 10) -> np.ndarray:
    """Trailing mean over the last ``window`` values along the last axis (shorter windows
    at the start); ``values`` a sequence or an array of any shape.

    Examples:
        >>> smooth([1.0, 3.0, 5.0, 7.0], window=2).tolist()
        [1.0, 2.0, 4.0, 6.0]
    """
    if window < 1:
        raise ValueError(f"smooth: window must be >= 1, got {window}; pass a positive count.")
    x = np.asarray(values, dtype=np.float64)
    c = np.cumsum(x, axis=-1)
    out = c.copy()
    out[..., window:] = c[..., window:] - c[..., :-window]
    return out / np.minimum(np.arange(1, x.shape[-1] + 1), window)
