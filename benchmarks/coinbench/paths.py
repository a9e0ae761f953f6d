"""Where the benchmark commands write: a fresh folder per call unless ``--out`` names one."""

from __future__ import annotations

import os
import time
from pathlib import Path

__all__ = ["BENCH_RUNS", "fresh_out", "prepare_out"]

#: parent of the fresh output folders (relative to the current directory)
BENCH_RUNS = Path("runs") / "bench"


def fresh_out(name: str) -> Path:
    """``runs/bench/<name>-<YYYYmmdd-HHMMSS>`` (with ``-2``, ``-3``... if taken); not created."""
    stem = BENCH_RUNS / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, i = stem, 1
    while path.exists():
        i += 1
        path = Path(f"{stem}-{i}")
    return path


def prepare_out(out: str | os.PathLike) -> Path:
    """Creates ``out`` (and its parents) and checks that it is a writable folder.

    Raises:
        OSError: with a one-line message naming the folder, when it cannot be written.
    """
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(
            f"cannot create the output folder {str(path)!r}: {err.strerror or err}"
        ) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OSError(f"the output folder {str(path)!r} is not writable")
    return path
