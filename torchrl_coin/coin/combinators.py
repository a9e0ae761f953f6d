"""Triggers built from other triggers: all of them, any of them, at most once."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from torchrl_coin.coin.triggers import DispersionTrigger, Trigger

__all__ = ["AllOf", "AnyOf", "OneShotTrigger"]


class _Composite(Trigger):
    def __init__(self, *triggers: Trigger) -> None:
        if len(triggers) == 1 and isinstance(triggers[0], Sequence):
            triggers = tuple(triggers[0])
        if not triggers or not all(isinstance(t, Trigger) for t in triggers):
            raise ValueError(
                f"{type(self).__name__}: expected one or more Trigger objects, got {triggers!r}."
            )
        self.triggers = list(triggers)
        self.uses_td_errors = any(t.uses_td_errors for t in self.triggers)
        self.uses_value_scale = any(t.uses_value_scale for t in self.triggers)
        self.uses_convergence = any(t.uses_convergence for t in self.triggers)
        self.uses_episodes = any(t.uses_episodes for t in self.triggers)
        self.decides_at_checks = all(t.decides_at_checks for t in self.triggers)

    def observe_episodes(self, returns: torch.Tensor) -> None:
        for t in self.triggers:
            t.observe_episodes(returns)

    def observe_steps(self, num_steps: int) -> None:
        for t in self.triggers:
            t.observe_steps(num_steps)

    def observe_td_errors(self, td_errors: torch.Tensor) -> None:
        for t in self.triggers:
            t.observe_td_errors(td_errors)

    def observe_convergence(self, **measurements: Any) -> None:
        for t in self.triggers:
            t.observe_convergence(**measurements)

    def observe_bonus(self, value_drop: float) -> None:
        for t in self.triggers:
            t.observe_bonus(value_drop)

    def fired(self) -> None:
        for t in self.triggers:
            t.fired()

    def metrics(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for t in self.triggers:
            out.update(t.metrics())
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"triggers": [t.state_dict() for t in self.triggers]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        for t, sd in zip(self.triggers, state_dict.get("triggers", [])):
            t.load_state_dict(sd)


class AllOf(_Composite):
    """Ready when every child trigger is ready (all children are asked each time).

    Examples:
        >>> import torch
        >>> from torchrl_coin.coin import AllOf, AnyOf, DispersionTrigger, OneShotTrigger, ScheduleTrigger
        >>> t = AllOf(ScheduleTrigger(2), DispersionTrigger(window=2, min_episodes_between=2))
        >>> t.observe_episodes(torch.tensor([10.0, 10.0]))
        >>> t.ready()
        True
    """

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        answers = [t.ready(value_scale) for t in self.triggers]
        return all(answers)


class AnyOf(_Composite):
    """Ready when at least one child trigger is ready (all children are asked each time).

    Examples:
        >>> import torch
        >>> from torchrl_coin.coin import AllOf, AnyOf, DispersionTrigger, OneShotTrigger, ScheduleTrigger
        >>> t = AnyOf(ScheduleTrigger(5), DispersionTrigger(window=2, min_episodes_between=2))
        >>> t.observe_episodes(torch.tensor([10.0, 10.0]))
        >>> t.ready()
        True
    """

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        answers = [t.ready(value_scale) for t in self.triggers]
        return any(answers)


class OneShotTrigger(Trigger):
    """Lets its inner trigger fire once, then never again.

    This is what the authors' reference code does in effect (its window bug
    allows at most one COIN iteration): ``OneShotTrigger(DispersionTrigger())``.

    Args:
        trigger (Trigger, optional): the inner trigger. Defaults to ``DispersionTrigger()``.

    Examples:
        >>> import torch
        >>> from torchrl_coin.coin import AllOf, AnyOf, DispersionTrigger, OneShotTrigger, ScheduleTrigger
        >>> t = OneShotTrigger(ScheduleTrigger(1))
        >>> t.observe_episodes(torch.zeros(1)); t.ready()
        True
        >>> t.fired(); t.observe_episodes(torch.zeros(5)); t.ready()
        False
    """

    def __init__(self, trigger: Trigger | None = None) -> None:
        if trigger is None:
            trigger = DispersionTrigger()
        if not isinstance(trigger, Trigger):
            raise ValueError(f"OneShotTrigger: expected a Trigger, got {trigger!r}.")
        self.trigger = trigger
        self.uses_td_errors = trigger.uses_td_errors
        self.uses_value_scale = trigger.uses_value_scale
        self.uses_convergence = trigger.uses_convergence
        self.uses_episodes = trigger.uses_episodes
        self.decides_at_checks = trigger.decides_at_checks
        self.done = False

    def observe_episodes(self, returns: torch.Tensor) -> None:
        self.trigger.observe_episodes(returns)

    def observe_steps(self, num_steps: int) -> None:
        self.trigger.observe_steps(num_steps)

    def observe_td_errors(self, td_errors: torch.Tensor) -> None:
        self.trigger.observe_td_errors(td_errors)

    def observe_convergence(self, **measurements: Any) -> None:
        self.trigger.observe_convergence(**measurements)

    def observe_bonus(self, value_drop: float) -> None:
        self.trigger.observe_bonus(value_drop)

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        return not self.done and self.trigger.ready(value_scale)

    def fired(self) -> None:
        self.done = True
        self.trigger.fired()

    def metrics(self) -> dict[str, float]:
        return self.trigger.metrics()

    def state_dict(self) -> dict[str, Any]:
        return {"done": self.done, "trigger": self.trigger.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.done = bool(state_dict.get("done", False))
        self.trigger.load_state_dict(state_dict.get("trigger", {}))
