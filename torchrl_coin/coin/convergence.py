"""A trigger for deep dual-COIN that means "the values have converged" (Definition 5).

Ten equal returns are not convergence: an untrained greedy agent has them too (CartPole:
ten returns of about 9 before any gradient step; MiniGrid: ten zeros). The
:class:`ConvergedTrigger` carries Definition 5 of the paper (the largest TD error along
the greedy trajectories falls under a threshold) to a learner with function
approximation, and adds what the tabular definition takes for granted:

* **learning has happened**: at least ``min_updates`` learner updates since the start
  (or since the previous iteration), and the mean value of a fixed probe set of states
  has moved by at least ``min_value_change`` value scales since learning began;
* **the greedy trajectories' TD errors are small on the reward's scale**: the mean
  ``|TD error|`` of the most recently collected transitions (what the greedy policy
  did lately, not old replay data), divided by ``max |r|``, is under ``threshold``.
  Dividing by ``|Q|`` instead would loosen the test as the offset grows, since every
  value grows by ``B / (1 - gamma)``;
* **the last iteration was absorbed** (continual use): the probe set's mean value has
  fallen by at least ``absorbed`` of the drop that the last bonus ``b`` asked for, so an
  iteration is never stacked on one the learner has not taken in.

Two options fit the tests to terminal values that do not follow ``B``
(``RewardOffset(terminal="plain")``, or ``"capped"`` where no step pays): there a value
``k`` steps before the ending holds ``B`` only ``k`` times, so an iteration lowers it by
about ``b`` per step left, not by ``b / (1 - gamma)``, and a charge that cancels the
ending's reward (the ending floor) keeps learned values near 0 on every scale.
``value_drop="horizon"`` asks the controller for the drop the terminal value in force
implies over the episodes seen (:func:`~torchrl_coin.coin.value_drop.iteration_value_drop`);
``accept_fitted=True`` also counts as learning a fall of the recent TD errors from at
least ``threshold`` (measured once learning began) to under it.

The controller (:class:`~torchrl_coin.DualCOIN`) measures these signals every
``check_every`` env steps and hands them over with :meth:`ConvergedTrigger.observe_convergence`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from torchrl_coin._numbers import check_nonnegative, check_positive_int
from torchrl_coin.coin.probes import ValueProbe
from torchrl_coin.coin.triggers import Trigger

__all__ = ["VALUE_DROPS", "ConvergedTrigger"]

#: what an iteration's value drop is measured against (see :class:`ConvergedTrigger`)
VALUE_DROPS = ("closed-form", "horizon")


class ConvergedTrigger(Trigger):
    """Fires when learning has happened, recent TD errors are small and the last bonus was absorbed.

    Keyword Args:
        threshold (float, optional): largest mean ``|TD error| / max |r|`` of the recent
            transitions that counts as converged. Defaults to ``0.1``.
        min_updates (int, optional): learner updates before the first iteration and
            between two. Defaults to ``5000``.
        min_value_change (float, optional): the probe set's mean value must have moved
            by this many value scales since learning began. Defaults to ``0.1``.
        absorbed (float, optional): fraction of the last bonus's value drop that the
            probe values must show before the next iteration. Defaults to ``0.5``.
        value_drop (str, optional): what that drop is: ``"closed-form"``
            (``b / (1 - gamma)``, default) or ``"horizon"`` (what the terminal value in
            force implies over the mean episode length; the controller computes it).
        accept_fitted (bool, optional): also count as learning that the recent TD errors
            fell from at least ``threshold`` to under it, where the probe values moved
            less than ``min_value_change``. Defaults to ``False``.
        once (bool, optional): at most one iteration. Defaults to ``False`` (continual).
        check_every (int, optional): env steps between two measurements (the controller
            reads it). Defaults to ``1000``.
        recent (int, optional): number of most recent transitions whose TD errors are
            measured (the controller reads them from its replay buffer, the latest written,
            or keeps copies of the batches it observes where the buffer's layout does not
            say which are the latest). Defaults to ``1000``.
        num_probe (int, optional): states in the probe set whose mean value the trigger
            watches (its :attr:`probe`, drawn from the replay buffer on first use).
            Defaults to ``256``.

    Examples:
        >>> t = ConvergedTrigger(threshold=0.1, min_updates=10, absorbed=0.5)
        >>> t.observe_convergence(updates=5, probe_value=0.0, td_error=0.0, reward_scale=1.0,
        ...                       value_scale=10.0)
        >>> t.ready()  # too few updates: learning has not happened
        False
        >>> t.observe_convergence(updates=20, probe_value=3.0, td_error=0.05, reward_scale=1.0,
        ...                       value_scale=10.0)
        >>> t.ready()  # values moved by 0.3 scales, TD error 0.05 < 0.1
        True
        >>> t.fired(); t.observe_bonus(value_drop=4.0)
        >>> t.observe_convergence(updates=40, probe_value=2.0, td_error=0.05, reward_scale=1.0,
        ...                       value_scale=10.0)
        >>> t.ready()  # fell by 1 of the 4 asked for: not absorbed yet
        False
        >>> t.observe_convergence(updates=60, probe_value=0.5, td_error=0.05, reward_scale=1.0,
        ...                       value_scale=10.0)
        >>> t.ready()  # fell by 2.5 >= 0.5 * 4
        True
    """

    uses_convergence = True
    uses_episodes = False
    decides_at_checks = True
    #: the measured TD errors are the loss's own (bootstrapped from its target network)
    bootstrap = "target"

    def __init__(
        self,
        *,
        threshold: float = 0.1,
        min_updates: int = 5000,
        min_value_change: float = 0.1,
        absorbed: float = 0.5,
        value_drop: str = "closed-form",
        accept_fitted: bool = False,
        once: bool = False,
        check_every: int = 1000,
        recent: int = 1000,
        num_probe: int = 256,
    ) -> None:
        self.threshold = check_nonnegative("ConvergedTrigger", "threshold", threshold)
        self.min_updates = check_positive_int(
            "ConvergedTrigger", "min_updates", min_updates, minimum=0
        )
        self.min_value_change = check_nonnegative(
            "ConvergedTrigger", "min_value_change", min_value_change
        )
        self.absorbed = check_nonnegative("ConvergedTrigger", "absorbed", absorbed)
        if self.absorbed > 1:
            raise ValueError(f"ConvergedTrigger: absorbed must be in [0, 1], got {absorbed!r}.")
        if value_drop not in VALUE_DROPS:
            raise ValueError(
                f"ConvergedTrigger: unknown value_drop {value_drop!r}; use one of {VALUE_DROPS}."
            )
        self.value_drop = value_drop
        if not isinstance(accept_fitted, bool):
            raise ValueError(
                f"ConvergedTrigger: accept_fitted must be a bool, got {accept_fitted!r}."
            )
        self.accept_fitted = accept_fitted
        self.once = bool(once)
        self.check_every = check_positive_int("ConvergedTrigger", "check_every", check_every)
        self.recent = check_positive_int("ConvergedTrigger", "recent", recent)
        #: the probe set and the window of recent transitions that the controller measures
        self.probe = ValueProbe(check_positive_int("ConvergedTrigger", "num_probe", num_probe))
        # state
        self.updates = 0
        self.updates_at_last = 0
        self.start_value: float | None = None  # probe mean value when learning began
        self.probe_value = math.nan
        self.td_ratio = math.nan
        self.value_moved = math.nan
        self.value_at_last: float | None = None  # probe mean value at the last iteration
        self.drop_needed = 0.0
        self.fired_count = 0
        self.saw_unfitted = False  # a TD ratio at or above threshold since learning began
        self._fresh = False

    def observe_convergence(
        self,
        *,
        updates: int,
        probe_value: float | None = None,
        td_error: float | None = None,
        reward_scale: float = 0.0,
        value_scale: float = 0.0,
    ) -> None:
        """Takes one measurement: learner updates so far, the probe set's mean value, the
        mean ``|TD error|`` of the recent transitions, ``max |r|`` and the value scale."""
        self.updates = int(updates)
        self._fresh = True
        if probe_value is None or not math.isfinite(probe_value):
            self.probe_value = math.nan
            return
        self.probe_value = float(probe_value)
        if self.updates == 0:
            return
        if self.start_value is None:
            self.start_value = self.probe_value
        scale = value_scale if value_scale > 0 else 1.0
        self.value_moved = abs(self.probe_value - self.start_value) / scale
        if td_error is None or not math.isfinite(td_error) or reward_scale <= 0:
            self.td_ratio = math.nan
        else:
            self.td_ratio = float(td_error) / reward_scale
            if self.td_ratio >= self.threshold:
                self.saw_unfitted = True

    def observe_bonus(self, value_drop: float) -> None:
        """The controller tells the value drop that the bonus just added asks for."""
        self.drop_needed = max(0.0, float(value_drop))

    @property
    def absorbed_fraction(self) -> float:
        """How much of the last iteration's value drop the probe set shows (``nan`` before one)."""
        if (
            self.value_at_last is None
            or self.drop_needed <= 0
            or not math.isfinite(self.probe_value)
        ):
            return math.nan
        return (self.value_at_last - self.probe_value) / self.drop_needed

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        if not self._fresh:
            return False
        self._fresh = False
        if self.once and self.fired_count > 0:
            return False
        if self.updates - self.updates_at_last < self.min_updates or self.start_value is None:
            return False
        if self.fired_count == 0 and not self._learned():
            return False
        if not (self.td_ratio < self.threshold):
            return False
        if self.value_at_last is not None and self.drop_needed > 0:
            return bool(self.absorbed_fraction >= self.absorbed)
        return True

    def _learned(self) -> bool:
        """Learning has happened: the probe values moved (nan-safe), or, with
        ``accept_fitted``, the recent TD errors fell from at least ``threshold``."""
        if self.value_moved >= self.min_value_change:
            return True
        return self.accept_fitted and self.saw_unfitted and self.td_ratio < self.threshold

    def fired(self) -> None:
        self.fired_count += 1
        self.updates_at_last = self.updates
        self.value_at_last = self.probe_value
        self.drop_needed = 0.0

    def metrics(self) -> dict[str, float]:
        out = {"updates": float(self.updates)}
        for name, value in (
            ("td_error_ratio", self.td_ratio),
            ("probe_value", self.probe_value),
            ("value_moved", self.value_moved),
            ("absorbed", self.absorbed_fraction),
        ):
            if math.isfinite(value):
                out[name] = float(value)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "updates": self.updates,
            "updates_at_last": self.updates_at_last,
            "start_value": self.start_value,
            "probe_value": self.probe_value,
            "td_ratio": self.td_ratio,
            "value_moved": self.value_moved,
            "value_at_last": self.value_at_last,
            "drop_needed": self.drop_needed,
            "fired_count": self.fired_count,
            "saw_unfitted": self.saw_unfitted,
            "probe": self.probe.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.updates = int(state_dict.get("updates", 0))
        self.updates_at_last = int(state_dict.get("updates_at_last", 0))
        sv = state_dict.get("start_value")
        self.start_value = None if sv is None else float(sv)
        self.probe_value = float(state_dict.get("probe_value", math.nan))
        self.td_ratio = float(state_dict.get("td_ratio", math.nan))
        self.value_moved = float(state_dict.get("value_moved", math.nan))
        va = state_dict.get("value_at_last")
        self.value_at_last = None if va is None else float(va)
        self.drop_needed = float(state_dict.get("drop_needed", 0.0))
        self.fired_count = int(state_dict.get("fired_count", 0))
        self.saw_unfitted = bool(state_dict.get("saw_unfitted", False))
        if "probe" in state_dict:  # checkpoints that kept it in the controller's state
            self.probe.load_state_dict(state_dict["probe"])
        self._fresh = False
