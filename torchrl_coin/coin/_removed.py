"""The keywords :class:`~torchrl_coin.DualCOIN` no longer takes, each with its new spelling."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar, cast

__all__ = ["REMOVED_KEYWORDS", "check_removed", "rejects_removed_keywords"]

_F = TypeVar("_F", bound=Callable[..., Any])

_TRIGGER = (
    "the dispersion trigger's options are its own: pass trigger=DispersionTrigger({}=...) "
    "(or trigger=OneShotTrigger(DispersionTrigger(...)) for 'one-shot')"
)
_START = "the start rule's options are its own: pass start=ScaledStart({}=...)"

#: removed keyword -> what to write instead
REMOVED_KEYWORDS: dict[str, str] = {
    "horizon": "the horizon T belongs to the paper's bonus rule: pass "
    "bonus_rule=make_bonus_rule('paper', gamma=..., horizon=T) (a DualBonus), or build "
    "the controller with DualCOIN.paper(loss, buffer, horizon=T)",
    "eps_b": "eps_b belongs to the bonus rules (DualBonus(gamma, horizon, eps_b=...), "
    "ReferenceBonus(gamma, eps_b=...), VanillaBonus(eps_b=...)) and the initial offset "
    "to the start (start=<the offset> or ScaledStart(initial=...))",
    "dispersion_threshold": _TRIGGER.format("threshold"),
    "window": _TRIGGER.format("window"),
    "min_episodes_between": _TRIGGER.format("min_episodes_between"),
    "trigger_options": "a trigger's options are its own: pass a trigger object, e.g. "
    "trigger=ConvergedTrigger(min_updates=...) or trigger=DispersionTrigger(window=...)",
    "bonus_fraction": "the share belongs to the bonus rule: pass "
    "bonus_rule=StartBonus(fraction=...) or bonus_rule=ScaledBonus(fraction=...)",
    "initial_offset": "the initial offset belongs to the start: pass start=<the offset> "
    "(no scaled start) or start=ScaledStart(initial=...)",
    "initial_fraction": "pass start=ScaledStart(fraction=...), or start=None for no "
    "scaled start (initial_fraction=None)",
    "scale_basis": _START.format("scale_basis"),
    "start_basis": _START.format("basis"),
    "start_floor": _START.format("floor"),
    "num_probe": "the probe set belongs to the trigger that reads it: pass "
    "trigger=ConvergedTrigger(num_probe=...) (or GreedyTDTrigger(num_probe=...))",
}


def check_removed(owner: str, kwargs: dict[str, Any]) -> None:
    """Raises a ``ValueError`` naming the new spelling of the first removed keyword in
    ``kwargs``.

    Examples:
        >>> check_removed("DualCOIN", {"gamma": 0.9})
        >>> check_removed("DualCOIN", {"start_floor": 0.5})
        Traceback (most recent call last):
        ...
        ValueError: DualCOIN: start_floor= was removed; the start rule's options are its own: pass start=ScaledStart(floor=...).
    """
    for name in kwargs:
        if name in REMOVED_KEYWORDS:
            raise ValueError(f"{owner}: {name}= was removed; {REMOVED_KEYWORDS[name]}.")


def rejects_removed_keywords(owner: str) -> Callable[[_F], _F]:
    """Wraps a function so that a removed keyword raises :func:`check_removed`'s error
    instead of Python's ``TypeError``; the signature shown is the function's own."""

    def decorate(fn: _F) -> _F:
        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            check_removed(owner, kwargs)
            return fn(*args, **kwargs)

        return cast(_F, wrapper)

    return decorate
