"""Triggers: *when* a COIN iteration happens.

A trigger receives signals from the controller that owns it
(:meth:`Trigger.observe_episodes`, :meth:`Trigger.observe_steps`,
:meth:`Trigger.observe_td_errors`), answers :meth:`Trigger.ready`, and is told
:meth:`Trigger.fired` after a COIN iteration. Each keeps only a few numbers of
state and serialises it with ``state_dict``/``load_state_dict``.

Built-in triggers:

* :class:`DispersionTrigger`: paper footnote 5 / the reference code; the returns
  of recent episodes are stable, ``std / (|mean| + 1e-5) < threshold``.
* :class:`TDErrorTrigger`: paper Definition 5; TD errors are small (relative to
  the value scale, for function approximation).
* :class:`ScheduleTrigger`: every N env steps or every N episodes (Figure 2).
* :class:`~torchrl_coin.coin.ConvergedTrigger` (``convergence.py``): Definition 5 for
  DQN, waiting for learning and for the last iteration to be absorbed.
* :class:`~torchrl_coin.coin.OneShotTrigger`, :class:`~torchrl_coin.coin.AllOf`,
  :class:`~torchrl_coin.coin.AnyOf` (``combinators.py``): at most once, combinations.

:func:`~torchrl_coin.coin.make_trigger` (``trigger_names.py``) builds one by name.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

import torch

from torchrl_coin._numbers import check_nonnegative, check_positive_int

__all__ = ["DispersionTrigger", "ScheduleTrigger", "TDErrorTrigger", "Trigger"]


class Trigger:
    """Base class of COIN triggers. Every signal method is a no-op by default."""

    #: whether the trigger reads TD errors (the controller then collects them)
    uses_td_errors: bool = False
    #: whether the trigger needs the value scale of the Q-function (see TDErrorTrigger)
    uses_value_scale: bool = False
    #: whether the trigger takes the controller's convergence measurements
    #: (:class:`~torchrl_coin.coin.ConvergedTrigger`)
    uses_convergence: bool = False
    #: whether :meth:`ready` depends on :meth:`observe_episodes` (the controller then hands
    #: over the returns of the batches it observed before it asks; true unless a trigger
    #: says otherwise)
    uses_episodes: bool = True
    #: whether :meth:`ready` is false, with no side effect, unless a convergence
    #: measurement (:meth:`observe_convergence`) arrived since it was last asked (the
    #: controller then skips its step between two measurements)
    decides_at_checks: bool = False

    def observe_episodes(self, returns: torch.Tensor) -> None:
        """Receives the returns of episodes that just ended, in order of ending."""

    def observe_steps(self, num_steps: int) -> None:
        """Receives the number of environment steps just collected."""

    def observe_td_errors(self, td_errors: torch.Tensor) -> None:
        """Receives absolute TD errors (one tensor per update or per sweep)."""

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        """Whether a COIN iteration should happen now.

        ``value_scale`` is a zero-argument callable returning the value scale of the
        Q-function; only triggers with ``uses_value_scale`` call it (it may cost a
        forward pass of the Q-network).
        """
        raise NotImplementedError

    def observe_convergence(
        self,
        *,
        updates: int,
        probe_value: float | None = None,
        td_error: float | None = None,
        reward_scale: float = 0.0,
        value_scale: float = 0.0,
    ) -> None:
        """Receives the controller's convergence measurements (see ConvergedTrigger)."""

    def observe_bonus(self, value_drop: float) -> None:
        """Receives the value drop ``b / (1 - gamma)`` that the iteration just made asks for."""

    def fired(self) -> None:
        """Called after a COIN iteration was performed."""

    def metrics(self) -> dict[str, float]:
        """Scalars describing the trigger's state, for loggers."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        return None


class DispersionTrigger(Trigger):
    """Fires when the returns of the last ``window`` episodes are stable.

    Dispersion is ``std / (|mean| + 1e-5)`` (population std, as ``numpy.std``)
    over the last ``window`` finished-episode returns. The trigger is ready when
    the window is full, at least ``min_episodes_between`` episodes ended since the
    previous COIN iteration (or since the start), and the dispersion is under
    ``threshold``. These are the reference code's rules, with its window bug
    fixed: the window slides over episodes, so iterations continue.

    Note that a stuck agent has stable returns too: all-zero sparse returns have
    dispersion 0 and fire this trigger every ``min_episodes_between`` episodes.

    Args:
        threshold (float, optional): dispersion threshold ``eps_disp``. Defaults to ``0.05``.
        window (int, optional): number of returns in the window, at least 2. Defaults to ``10``.
        min_episodes_between (int, optional): episodes between two iterations. Defaults to ``10``.

    Examples:
        >>> import torch
        >>> t = DispersionTrigger(threshold=0.05, window=3, min_episodes_between=3)
        >>> t.observe_episodes(torch.tensor([100.0, 101.0]))
        >>> t.ready()
        False
        >>> t.observe_episodes(torch.tensor([100.5]))
        >>> t.ready(), round(t.dispersion, 4)
        (True, 0.0041)
    """

    def __init__(
        self, threshold: float = 0.05, window: int = 10, min_episodes_between: int = 10
    ) -> None:
        self.threshold = check_nonnegative("DispersionTrigger", "threshold", threshold)
        self.window = check_positive_int("DispersionTrigger", "window", window, minimum=2)
        self.min_episodes_between = check_positive_int(
            "DispersionTrigger", "min_episodes_between", min_episodes_between, minimum=0
        )
        self._returns: deque[float] = deque(maxlen=self.window)
        self.episodes_since = 0
        self._dispersion: float | None = None  # of the current window; None: to compute

    def observe_episodes(self, returns: torch.Tensor) -> None:
        values = returns.detach().reshape(-1).double().tolist()
        if values:
            self._returns.extend(values)
            self._dispersion = None
        self.episodes_since += len(values)

    @property
    def dispersion(self) -> float:
        """Dispersion of the current window (``nan`` while it holds fewer than 2 returns).

        Computed once per window (the controller asks at every env step; the window
        only changes when an episode ends)."""
        if self._dispersion is None:
            if len(self._returns) < 2:
                return float("nan")
            values = torch.tensor(list(self._returns), dtype=torch.float64)
            mean = values.mean()
            std = values.std(unbiased=False)
            self._dispersion = float(std / (mean.abs() + 1e-5))
        return self._dispersion

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        if len(self._returns) < self.window or self.episodes_since < self.min_episodes_between:
            return False
        d = self.dispersion
        return math.isfinite(d) and d < self.threshold

    def fired(self) -> None:
        self.episodes_since = 0

    def metrics(self) -> dict[str, float]:
        return {"dispersion": self.dispersion}

    def state_dict(self) -> dict[str, Any]:
        return {"returns": list(self._returns), "episodes_since": self.episodes_since}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._returns = deque(state_dict.get("returns", []), maxlen=self.window)
        self.episodes_since = int(state_dict.get("episodes_since", 0))
        self._dispersion = None


class TDErrorTrigger(Trigger):
    """Fires when TD errors have converged (paper, Definition 5).

    The statistic is computed over the last ``window`` TD-error tensors received:
    ``reduction="max"`` takes the largest absolute TD error (Definition 5: the
    largest ``|TD error|`` along the greedy trajectories, as used by
    :class:`~torchrl_coin.TabularCOIN`); ``reduction="mean"`` the mean absolute
    TD error (robust for DQN, where each tensor is one sampled minibatch).

    With ``relative=True`` the statistic is divided by the value scale that the
    controller passes to :meth:`ready` (for DQN: the mean of ``|max_a Q(s, a)|``
    over sampled visited states), so one threshold serves tasks with values of
    any size. The trigger is ready once ``window`` tensors arrived since the last
    iteration and the statistic is under ``threshold``.

    Args:
        threshold (float): the threshold ``eps``.

    Keyword Args:
        window (int, optional): TD-error tensors in the window. Defaults to ``100``.
        reduction (str, optional): ``"mean"`` or ``"max"``. Defaults to ``"mean"``.
        relative (bool, optional): divide by the value scale. Defaults to ``True``.
        min_updates_between (int, optional): TD-error tensors between two iterations.
            Defaults to ``window``.

    Examples:
        >>> import torch
        >>> t = TDErrorTrigger(0.1, window=2, reduction="max", relative=False)
        >>> t.observe_td_errors(torch.tensor([0.5, 0.01]))
        >>> t.observe_td_errors(torch.tensor([0.02]))
        >>> t.ready()
        False
        >>> t.observe_td_errors(torch.tensor([0.05, 0.01]))
        >>> t.ready(), round(t.statistic, 6)
        (True, 0.05)
    """

    uses_td_errors = True
    uses_episodes = False

    def __init__(
        self,
        threshold: float,
        *,
        window: int = 100,
        reduction: str = "mean",
        relative: bool = True,
        min_updates_between: int | None = None,
    ) -> None:
        self.threshold = check_nonnegative("TDErrorTrigger", "threshold", threshold)
        self.window = check_positive_int("TDErrorTrigger", "window", window)
        if reduction not in ("mean", "max"):
            raise ValueError(
                f"TDErrorTrigger: reduction must be 'mean' or 'max', got {reduction!r}."
            )
        self.reduction = reduction
        self.relative = bool(relative)
        self.uses_value_scale = self.relative
        self.min_updates_between = check_positive_int(
            "TDErrorTrigger",
            "min_updates_between",
            self.window if min_updates_between is None else min_updates_between,
            minimum=0,
        )
        self._stats: deque[float] = deque(maxlen=self.window)
        self.updates_since = 0
        self._last_ratio = float("nan")

    def observe_td_errors(self, td_errors: torch.Tensor) -> None:
        td = td_errors.detach().abs().reshape(-1)
        if td.numel() == 0:
            return
        stat = float(td.max() if self.reduction == "max" else td.mean())
        if not math.isfinite(stat):
            return
        self._stats.append(stat)
        self.updates_since += 1

    @property
    def statistic(self) -> float:
        """The window's TD-error statistic (absolute, before dividing by the value scale)."""
        if not self._stats:
            return float("nan")
        if self.reduction == "max":
            return max(self._stats)
        return sum(self._stats) / len(self._stats)

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        if len(self._stats) < self.window or self.updates_since < self.min_updates_between:
            return False
        stat = self.statistic
        if self.relative:
            scale = value_scale() if value_scale is not None else None
            if scale is None or not math.isfinite(scale):
                return False
            stat = stat / (abs(scale) + 1e-5)
        self._last_ratio = stat
        return stat < self.threshold

    def fired(self) -> None:
        self.updates_since = 0
        self._stats.clear()

    def metrics(self) -> dict[str, float]:
        return {"td_error": self.statistic, "td_error_ratio": self._last_ratio}

    def state_dict(self) -> dict[str, Any]:
        return {"stats": list(self._stats), "updates_since": self.updates_since}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._stats = deque(state_dict.get("stats", []), maxlen=self.window)
        self.updates_since = int(state_dict.get("updates_since", 0))


class ScheduleTrigger(Trigger):
    """Fires every ``every`` environment steps or every ``every`` episodes.

    Args:
        every (int): the period.

    Keyword Args:
        unit (str, optional): ``"episodes"`` or ``"steps"``. Defaults to ``"episodes"``.

    Examples:
        >>> import torch
        >>> t = ScheduleTrigger(2000, unit="episodes")
        >>> t.observe_episodes(torch.zeros(1999))
        >>> t.ready()
        False
        >>> t.observe_episodes(torch.zeros(1))
        >>> t.ready()
        True
    """

    def __init__(self, every: int, *, unit: str = "episodes") -> None:
        self.every = check_positive_int("ScheduleTrigger", "every", every)
        if unit not in ("episodes", "steps"):
            raise ValueError(f"ScheduleTrigger: unit must be 'episodes' or 'steps', got {unit!r}.")
        self.unit = unit
        self.uses_episodes = unit == "episodes"
        self.count = 0

    def observe_episodes(self, returns: torch.Tensor) -> None:
        if self.unit == "episodes":
            self.count += int(returns.numel())

    def observe_steps(self, num_steps: int) -> None:
        if self.unit == "steps":
            self.count += int(num_steps)

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        return self.count >= self.every

    def fired(self) -> None:
        self.count = max(0, self.count - self.every)

    def metrics(self) -> dict[str, float]:
        return {f"{self.unit}_since": float(self.count)}

    def state_dict(self) -> dict[str, Any]:
        return {"count": self.count}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.count = int(state_dict.get("count", 0))
