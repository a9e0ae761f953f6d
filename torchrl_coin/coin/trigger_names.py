"""Triggers by name: what :class:`~torchrl_coin.training.DQNConfig`'s ``trigger`` and
the command line's ``--trigger`` choose from."""

from __future__ import annotations

from typing import Any

from torchrl_coin.coin.combinators import OneShotTrigger
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.greedy_td import GreedyTDTrigger
from torchrl_coin.coin.triggers import DispersionTrigger, Trigger

__all__ = ["TRIGGER_NAMES", "make_trigger"]


#: the trigger names that :func:`make_trigger` builds
TRIGGER_NAMES = ("converged", "converged-once", "dispersion", "greedy-td", "one-shot")


def make_trigger(trigger: str | Trigger, **options: Any) -> Trigger:
    """Builds a trigger from a name, or returns the object given.

    Names: ``"dispersion"`` (:class:`DispersionTrigger`), ``"one-shot"`` (the same, at
    most once), ``"converged"`` (:class:`~torchrl_coin.coin.ConvergedTrigger`, continual),
    ``"converged-once"`` (the same with ``once=True``) and ``"greedy-td"``
    (:class:`~torchrl_coin.coin.GreedyTDTrigger`: Definition 5 on the latest collected
    transitions). ``options`` are the chosen trigger's keyword arguments (for the dispersion
    triggers: ``threshold``, ``window``, ``min_episodes_between``); a trigger object takes
    none: its options are its own.

    Examples:
        >>> from torchrl_coin.coin import ScheduleTrigger, make_trigger
        >>> make_trigger("one-shot", window=5).trigger.window
        5
        >>> make_trigger(ScheduleTrigger(3), window=5)
        Traceback (most recent call last):
        ...
        ValueError: make_trigger: options {'window': 5} were given beside a ScheduleTrigger object; a trigger object's options are its own: set them when you build it.
    """
    if isinstance(trigger, Trigger):
        if options:
            raise ValueError(
                f"make_trigger: options {options} were given beside a {type(trigger).__name__} "
                "object; a trigger object's options are its own: set them when you build it."
            )
        return trigger
    if trigger == "dispersion":
        return DispersionTrigger(**options)
    if trigger == "one-shot":
        return OneShotTrigger(DispersionTrigger(**options))
    if trigger in ("converged", "converged-once"):
        if trigger == "converged-once":
            options = {**options, "once": True}
        return ConvergedTrigger(**options)
    if trigger == "greedy-td":
        return GreedyTDTrigger(**options)
    raise ValueError(
        f"unknown trigger {trigger!r}: use one of {TRIGGER_NAMES} or a Trigger object "
        "(DispersionTrigger, TDErrorTrigger, ScheduleTrigger, OneShotTrigger, AllOf, AnyOf, "
        "ConvergedTrigger, GreedyTDTrigger)."
    )
