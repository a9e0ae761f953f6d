"""Where a result came from: the checkout's commit and whether the files that run were
edited since (a run file records both), the machine in words; and writing a result file."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["code_commit", "machine_line", "package_root", "write_json"]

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


def package_root() -> Path:
    """The checkout the imported ``torchrl_coin`` comes from (``PYTHONPATH`` may name
    another tree than this script's, a worktree of another commit).

    Examples:
        >>> (package_root() / "torchrl_coin").is_dir()
        True
    """
    import torchrl_coin

    return Path(torchrl_coin.__file__).resolve().parents[1]


def machine_line(threads: int = 1) -> str:
    """The machine a timing ran on, in words (cores, GPU, torch, threads, Python).

    Examples:
        >>> "CPU cores" in machine_line()
        True
    """
    import torch

    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (
        f"{os.cpu_count()} CPU cores ({platform.machine()}), {gpu}, torch {torch.__version__}, "
        f"threads {threads}, Python {platform.python_version()}"
    )


def write_json(path: str, result: dict[str, Any]) -> None:
    """Writes a benchmark's result to ``path`` (its folder made if needed), indented."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(result, f, indent=2)
