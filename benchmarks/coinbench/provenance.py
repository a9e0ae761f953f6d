"""Which code made a result: the checkout's commit and whether the files that run were
edited since (a run file records both)."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

__all__ = ["code_commit"]

ROOT = Path(__file__).resolve().parents[2]


def code_commit(*paths: str, root: Path = ROOT) -> dict[str, Any]:
    """``{"commit": HEAD, "dirty": bool}`` of the checkout at ``root`` (this one by
    default), ``dirty`` when any of ``paths`` (relative to the checkout's root) differs
    from HEAD; ``None`` for both outside a git checkout.

    Examples:
        >>> sorted(code_commit("torchrl_coin"))
        ['commit', 'dirty']
    """
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", *paths],
            cwd=root,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}
    return {"commit": head, "dirty": bool(dirty)}
