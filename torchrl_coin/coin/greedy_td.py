"""Definition 5 for a deep learner: the TD errors of fresh greedy behaviour have settled.

The paper's tabular trigger (Definition 5) fires when the largest ``|TD error|`` along
the greedy trajectories falls under a threshold. :class:`GreedyTDTrigger` carries it
to DQN as directly as it goes:

* the transitions are the latest ones collected (what the policy did lately, not old
  replay data); with greedy acting they are the greedy trajectories;
* their TD errors are measured with the current network, target network and offset
  (the controller runs the loss on them without gradients) and compared with the
  reward's scale, ``mean |TD error| / max |r|``; dividing by ``|Q|`` would loosen
  the test as the offset grows, since every value grows by ``B / (1 - gamma)``;
* the TD errors bootstrap from the *online* network (``bootstrap="online"``): the
  Bellman residual of the current Q-function. A loss measures them against the target
  network, which the online network fits within a few updates while the target itself
  is still moving: after an iteration those errors are small long before the values
  have absorbed the bonus (a drop of ``b / (1 - gamma)`` takes on the order of
  ``1 / (tau (1 - gamma))`` updates to travel through a soft-updated target);
* the test must hold at ``patience`` consecutive measurements, so one lucky window
  does not fire it.

Nothing else gates it: no test of how far the values moved, no test that the last
bonus was absorbed (an iteration raises every TD error until the learner has taken it
in, which resets the streak by itself). ``min_updates`` only spaces iterations by a
fixed number of learner updates, so the trigger cannot be blocked indefinitely by
anything but unsettled TD errors.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch

from torchrl_coin._numbers import check_nonnegative, check_positive_int
from torchrl_coin.coin.probes import ValueProbe
from torchrl_coin.coin.triggers import Trigger

__all__ = ["BOOTSTRAPS", "GreedyTDTrigger", "online_bootstrap"]

#: what the measured TD errors bootstrap from: the online network (the Bellman residual of
#: the current Q-function) or the loss's target network (what the loss itself measures)
BOOTSTRAPS = ("online", "target")


@contextmanager
def online_bootstrap(loss_module: Any) -> Iterator[None]:
    """Within the block, the loss's target network holds the online network's parameters,
    so that the TD errors it writes are the current Q-function's Bellman residual; the
    target parameters are restored on exit.

    Examples:
        >>> import torch
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> actor = QValueActor(MLP(in_features=2, out_features=2, num_cells=[4]),
        ...                     in_keys=["observation"], spec=OneHot(2))
        >>> loss = DQNLoss(actor, action_space="one-hot", delay_value=True)
        >>> with torch.no_grad():
        ...     _ = loss.target_value_network_params.data.apply_(lambda p: p.zero_())
        >>> with online_bootstrap(loss):
        ...     same = (loss.target_value_network_params.data == loss.value_network_params.data).all()
        >>> bool(same), bool((loss.target_value_network_params.data == 0).all())
        (True, True)
    """
    target = getattr(loss_module, "target_value_network_params", None)
    online = getattr(loss_module, "value_network_params", None)
    if target is None or online is None:
        yield
        return
    with torch.no_grad():
        saved = target.data.clone()
        target.data.update_(online.data)
    try:
        yield
    finally:
        with torch.no_grad():
            target.data.update_(saved)


class GreedyTDTrigger(Trigger):
    """Fires when the latest transitions' TD errors stay small on the reward's scale.

    The controller (:class:`~torchrl_coin.DualCOIN`) measures every ``check_every`` env
    steps the mean ``|TD error|`` of the latest ``recent`` collected transitions under
    the current offset and hands it over with :meth:`observe_convergence`.

    Keyword Args:
        threshold (float, optional): largest ``mean |TD error| / max |r|`` that counts as
            settled. Defaults to ``0.05``.
        patience (int, optional): consecutive settled measurements needed. Defaults to ``3``.
        min_updates (int, optional): learner updates before the first iteration and
            between two. Defaults to ``2000``.
        check_every (int, optional): env steps between two measurements. Defaults to ``1000``.
        recent (int, optional): the latest transitions measured. Defaults to ``1000``.
        bootstrap (str, optional): ``"online"`` (the Bellman residual of the current
            Q-function) or ``"target"`` (the loss's own TD errors). Defaults to ``"online"``.
        num_probe (int, optional): states in the probe set (its :attr:`probe`, whose
            values the controller's optimism gap reads). Defaults to ``256``.

    Examples:
        >>> t = GreedyTDTrigger(threshold=0.1, patience=2, min_updates=10)
        >>> t.observe_convergence(updates=20, td_error=0.05, reward_scale=1.0)
        >>> t.ready()  # one settled measurement of the two asked for
        False
        >>> t.observe_convergence(updates=40, td_error=0.02, reward_scale=1.0)
        >>> t.ready()
        True
        >>> t.fired(); t.observe_convergence(updates=45, td_error=0.01, reward_scale=1.0)
        >>> t.ready()  # the streak starts again after an iteration
        False
    """

    uses_convergence = True
    uses_episodes = False
    decides_at_checks = True
    #: an iteration asks for the closed-form value drop ``b / (1 - gamma)`` (the controller
    #: reports it; this trigger does not gate on it)
    value_drop = "closed-form"

    def __init__(
        self,
        *,
        threshold: float = 0.05,
        patience: int = 3,
        min_updates: int = 2000,
        check_every: int = 1000,
        recent: int = 1000,
        bootstrap: str = "online",
        num_probe: int = 256,
    ) -> None:
        self.threshold = check_nonnegative("GreedyTDTrigger", "threshold", threshold)
        self.patience = check_positive_int("GreedyTDTrigger", "patience", patience)
        self.min_updates = check_positive_int(
            "GreedyTDTrigger", "min_updates", min_updates, minimum=0
        )
        self.check_every = check_positive_int("GreedyTDTrigger", "check_every", check_every)
        self.recent = check_positive_int("GreedyTDTrigger", "recent", recent)
        if bootstrap not in BOOTSTRAPS:
            raise ValueError(
                f"GreedyTDTrigger: bootstrap must be one of {BOOTSTRAPS}, got {bootstrap!r}."
            )
        self.bootstrap = bootstrap
        #: the probe set and the window of recent transitions that the controller measures
        self.probe = ValueProbe(check_positive_int("GreedyTDTrigger", "num_probe", num_probe))
        self.updates = 0
        self.updates_at_last = 0
        self.td_ratio = math.nan
        self.streak = 0
        self.fired_count = 0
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
        """Takes one measurement: learner updates so far, the mean ``|TD error|`` of the
        latest transitions and ``max |r|``. Other measurements are ignored."""
        self.updates = int(updates)
        self._fresh = True
        if td_error is None or not math.isfinite(td_error) or reward_scale <= 0:
            self.td_ratio = math.nan
            self.streak = 0
            return
        self.td_ratio = float(td_error) / float(reward_scale)
        self.streak = self.streak + 1 if self.td_ratio < self.threshold else 0

    def ready(self, value_scale: Callable[[], float | None] | None = None) -> bool:
        if not self._fresh:
            return False
        self._fresh = False
        if self.updates - self.updates_at_last < self.min_updates:
            return False
        return self.streak >= self.patience

    def fired(self) -> None:
        self.fired_count += 1
        self.updates_at_last = self.updates
        self.streak = 0

    def metrics(self) -> dict[str, float]:
        out = {"updates": float(self.updates), "settled_streak": float(self.streak)}
        if math.isfinite(self.td_ratio):
            out["td_error_ratio"] = self.td_ratio
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "updates": self.updates,
            "updates_at_last": self.updates_at_last,
            "td_ratio": self.td_ratio,
            "streak": self.streak,
            "fired_count": self.fired_count,
            "probe": self.probe.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.updates = int(state_dict.get("updates", 0))
        self.updates_at_last = int(state_dict.get("updates_at_last", 0))
        self.td_ratio = float(state_dict.get("td_ratio", math.nan))
        self.streak = int(state_dict.get("streak", 0))
        self.fired_count = int(state_dict.get("fired_count", 0))
        if "probe" in state_dict:  # checkpoints that kept it in the controller's state
            self.probe.load_state_dict(state_dict["probe"])
        self._fresh = False
