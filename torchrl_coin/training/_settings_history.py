""":class:`~torchrl_coin.training.DQNConfig`'s fields across versions: those added since
checkpoints were first written (with the behaviour runs without them had) and those
removed (with the spelling that replaced them)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["ADDED_SETTINGS", "REMOVED_SETTINGS", "removed_setting_error", "upgrade_settings"]

# DQNConfig fields added after checkpoints were first written, with the behaviour that
# runs without the field had (what a checkpoint lacking the field was trained with)
ADDED_SETTINGS: dict[str, Any] = {
    "loss": "dqn",
    "other_actions_weight": 1.0,
    "device": "cpu",
    "compile": False,
    "compile_mode": None,
}

#: removed DQNConfig fields
REMOVED_SETTINGS = ("terminal_correction",)

# terminal_correction's values as terminal modes (None: terminal=None, dual-COIN's "capped")
_TERMINAL_OF_CORRECTION: dict[bool | None, str | None] = {
    True: "closed-form",
    False: "plain",
    None: None,
}


def removed_setting_error(name: str, value: Any) -> TypeError:
    """The error for a removed field given to ``DQNConfig``, naming what to write instead.

    Examples:
        >>> print(removed_setting_error("terminal_correction", True))
        DQNConfig: terminal_correction was removed; terminal_correction=True is spelled terminal='closed-form'.
    """
    if name != "terminal_correction":
        raise ValueError(f"removed_setting_error: {name!r} is not a removed setting.")
    if value is None or isinstance(value, bool):
        mode = _TERMINAL_OF_CORRECTION[value]
        spelled = (
            f"terminal={mode!r}"
            if mode is not None
            else "terminal=None (the default: dual-COIN's 'capped')"
        )
        return TypeError(
            f"DQNConfig: terminal_correction was removed; terminal_correction={value!r} is "
            f"spelled {spelled}."
        )
    return TypeError(
        "DQNConfig: terminal_correction was removed; use terminal='closed-form' (it was "
        "terminal_correction=True) or terminal='plain' (False)."
    )


def upgrade_settings(stored: Mapping[str, Any]) -> dict[str, Any]:
    """A checkpoint's settings in today's fields: an added field gets the value runs had
    before it, and ``terminal_correction`` becomes the ``terminal`` mode it stood for
    (``terminal`` itself won where it was set).

    Examples:
        >>> upgrade_settings({"terminal": None, "terminal_correction": True, "loss": "dqn"})["terminal"]
        'closed-form'
    """
    out = {**{k: v for k, v in ADDED_SETTINGS.items() if k not in stored}, **stored}
    if "terminal_correction" in out:
        correction = out.pop("terminal_correction")
        if out.get("terminal") is None and (correction is None or isinstance(correction, bool)):
            out["terminal"] = _TERMINAL_OF_CORRECTION[correction]
    return out
