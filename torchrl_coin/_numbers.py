"""Checks of numeric options (integers and non-negative numbers), shared by the package's
parts: each part calls them where it declares the option, with its own name in the error."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["check_nonnegative", "check_positive_int"]


def check_positive_int(owner: str, name: str, value: Any, minimum: int = 1) -> int:
    """``value`` if it is an integer of at least ``minimum`` (not a bool), else a
    ``ValueError`` naming ``owner``'s option ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{owner}: {name} must be an integer >= {minimum}, got {value!r}.")
    return value


def check_nonnegative(owner: str, name: str, value: Any) -> float:
    """``value`` as a float if it is a finite number of at least 0, else a ``ValueError``
    naming ``owner``'s option ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be a number >= 0, got {value!r}.") from None
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{owner}: {name} must be a finite number >= 0, got {value!r}.")
    return v
