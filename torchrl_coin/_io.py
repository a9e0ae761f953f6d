"""Files written atomically: checkpoints, episode-return CSVs and JSON summaries.

Each writer goes through a temporary file in the target's folder, fsyncs it and
renames it over the target, so a reader (or a run killed mid-write) never sees a
half-written file.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

__all__ = [
    "atomic_write",
    "atomic_write_text",
    "read_episode_csv",
    "write_episode_csv",
    "write_json",
]


def atomic_write(
    path: str | os.PathLike, write: Callable[[IO[Any]], None], *, binary: bool = False
) -> Path:
    """Calls ``write(fh)`` on a temporary file next to ``path``, fsyncs it and renames it over
    ``path``: readers (and a run killed mid-write) never see a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"newline": ""})) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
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
) -> Path:
    """Writes ``env_step,episode_return[,extra columns]`` rows atomically."""
    extra = dict(extra or {})
    for name, col in extra.items():
        if len(col) != len(steps):
            raise ValueError(
                f"write_episode_csv: column {name!r} has {len(col)} rows, expected {len(steps)}."
            )
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["env_step", "episode_return", *extra])
    for i, (s, r) in enumerate(zip(steps, returns)):
        writer.writerow([s, r, *(extra[k][i] for k in extra)])
    return atomic_write_text(path, buf.getvalue())


def read_episode_csv(path: str | os.PathLike) -> tuple[list[int], list[float]]:
    """Reads the ``env_step`` and ``episode_return`` columns of a CSV written by this package."""
    steps, returns = [], []
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = {"env_step", "episode_return"} - set(reader.fieldnames or [])
        if missing:
            raise ValueError(f"read_episode_csv: {path} lacks the column(s) {sorted(missing)}.")
        for row in reader:
            steps.append(int(float(row["env_step"])))
            returns.append(float(row["episode_return"]))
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
