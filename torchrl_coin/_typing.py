"""Typing helpers where a dependency's annotation is narrower than what it accepts."""

from __future__ import annotations

from typing import cast

from tensordict.utils import NestedKey

__all__ = ["module_keys"]


def module_keys(*keys: NestedKey) -> list[str | tuple[str]]:
    """``list(keys)``, typed for ``TensorDictModuleBase.in_keys`` / ``out_keys``.

    tensordict annotates those setters as ``list[str | tuple[str]]`` (one-element tuples),
    while they take any nested key, e.g. ``("next", "state")``.

    Examples:
        >>> module_keys("state", ("next", "state"))
        ['state', ('next', 'state')]
    """
    return cast("list[str | tuple[str]]", list(keys))
