"""How :class:`~torchrl_coin.DualCOIN` reads the value network: Q-values of visited
states (``S_eta``, :class:`ValueReader`) and the converged trigger's probe measurements
(:class:`ConvergenceMeter`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_coin.coin.combinators import OneShotTrigger, _Composite
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.greedy_td import GreedyTDTrigger, online_bootstrap
from torchrl_coin.coin.optimism import OptimismGap
from torchrl_coin.coin.probes import ValueProbe
from torchrl_coin.coin.scale import RewardScale
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.coin.value_drop import iteration_value_drop, terminal_charge

__all__ = ["ConvergenceMeter", "ValueReader", "find_converged"]


class ValueReader:
    """Samples stored states and runs the value network on them (without gradients).

    Args:
        value_network: the Q-value network, or ``None``.
        replay_buffer: the replay buffer of visited states, or ``None``.
        num_states (int): size of the ``S_eta`` sample.
        seed (int): seed of its own generator (its state is :meth:`state_dict`).
        action_value (NestedKey): where the network writes its Q-values.
    """

    def __init__(
        self,
        value_network: Any,
        replay_buffer: Any,
        num_states: int,
        seed: int,
        action_value: NestedKey = "action_value",
    ) -> None:
        self.value_network = value_network
        self.replay_buffer = replay_buffer
        self.num_states = num_states
        self.action_value = action_value
        self.generator = torch.Generator().manual_seed(int(seed))

    def sample_states(self, num_states: int | None = None) -> TensorDictBase | None:
        """Stored transitions for ``S_eta``: all of them when the buffer holds at most
        ``num_states``, else a uniform sample drawn with the reader's generator;
        ``None`` when the buffer is empty."""
        rb = self.replay_buffer
        n = len(rb) if rb is not None else 0
        if n == 0:
            return None
        k = num_states or self.num_states
        if n <= k:  # the whole buffer is the sample
            return rb.storage[torch.arange(n)]
        idx = torch.randint(n, (k,), generator=self.generator)
        return rb.storage[idx]

    def q_values(self) -> torch.Tensor | None:
        """Q-values ``[N, num_actions]`` of a sample of visited states (``None`` if the
        buffer is empty or there is no network)."""
        states = self.sample_states()
        if states is None or self.value_network is None:
            return None
        in_keys = getattr(self.value_network, "in_keys", None)
        if in_keys:
            states = states.select(*in_keys, strict=False)
        return self.forward_q(states)

    def forward_q(self, states: TensorDictBase) -> torch.Tensor:
        """The network's Q-values ``[N, num_actions]`` on ``states``, on its device."""
        device = next(iter(self.value_network.parameters()), torch.empty(0)).device
        states = states.to(device)
        with torch.no_grad():
            out = self.value_network(states)
        q = out.get(self.action_value, None)
        if q is None:
            raise KeyError(
                f"DualCOIN: the value network wrote no {self.action_value!r}; pass "
                "keys=COINKeys(action_value=...) (QValueActor writes 'action_value')."
            )
        return q.reshape(-1, q.shape[-1])

    def state_dict(self) -> dict[str, Any]:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        gen = state_dict.get("generator")
        if gen is not None:
            self.generator.set_state(gen)


class ConvergenceMeter:
    """Measures what the converged trigger reads, every ``check_every`` frames: the mean
    value of the probe set, the recent transitions' TD error and the optimism gap.

    The probe set is the converged trigger's (:attr:`ConvergedTrigger.probe`); without
    such a trigger the meter keeps one of its own for the optimism gap.
    """

    def __init__(
        self,
        trigger: Trigger,
        reader: ValueReader,
        reward_offset: Any,
        loss_module: Any,
        td_error_key: NestedKey,
    ) -> None:
        self.settings = find_converged(trigger)
        self.owns_probe = self.settings is None
        settings = self.settings or ConvergedTrigger()
        self.probe: ValueProbe = settings.probe if self.settings else ValueProbe(256)
        self.check_every = settings.check_every
        self.recent = settings.recent
        self.value_drop = settings.value_drop
        self.bootstrap = settings.bootstrap
        self.trigger = trigger
        self.reader = reader
        self.reward_offset = reward_offset
        self.loss_module = loss_module
        self.td_error_key = td_error_key
        self.next_check = 0
        self.optimism = OptimismGap()  # the probe set's optimism gap since the last iteration

    def probe_q(self) -> torch.Tensor | None:
        """Q-values ``[N, A]`` of the probe set (drawn on first use; ``None`` if it cannot be)."""
        if self.reader.value_network is None:
            return None
        if self.probe.states is None:
            states = self.reader.sample_states(self.probe.size)
            if states is None:
                return None
            self.probe.set_states(states, getattr(self.reader.value_network, "in_keys", None))
        probe_states = self.probe.states
        return None if probe_states is None else self.reader.forward_q(probe_states.clone())

    def probe_value(self) -> float | None:
        """Mean of ``max_a Q(s, a)`` over the probe set."""
        q = self.probe_q()
        return None if q is None else float(q.max(-1).values.mean())

    def recent_td_error(self) -> float | None:
        """Mean ``|TD error|`` of the last collected transitions, with the current offset."""
        if self.loss_module is not None and self.bootstrap == "online":
            with online_bootstrap(self.loss_module):
                return self.probe.recent_td_error(
                    self.loss_module, self.reward_offset, self.td_error_key
                )
        return self.probe.recent_td_error(self.loss_module, self.reward_offset, self.td_error_key)

    def measure(
        self,
        frames: int,
        updates: int,
        scale: RewardScale,
        value_scale: float | Callable[[], float],
    ) -> None:
        """Hands the trigger a measurement when one is due (and learning has begun);
        ``value_scale`` may be a callable, called only then."""
        if frames < self.next_check or updates == 0:
            return
        if callable(value_scale):
            value_scale = value_scale()
        self.next_check = frames + self.check_every
        if self.optimism.reference is not None:
            q = self.probe_q()
            if q is not None:
                self.optimism.measure(q)
        self.trigger.observe_convergence(
            updates=updates,
            probe_value=self.probe_value(),
            td_error=self.recent_td_error(),
            reward_scale=scale.reward_scale,
            value_scale=value_scale,
        )

    def mark_optimism(self, bonus: float, gamma: float) -> None:
        """Takes the probe set's greedy actions at an iteration as the optimism reference."""
        q = self.probe_q()
        if q is not None and bonus > 0:
            self.optimism.mark(q, bonus / (1.0 - gamma))
            self.optimism.measure(q)  # at the iteration: no greedy action changed yet

    def iteration_drop(
        self, before: float, bonus: float, gamma: float, frames: int, episodes: int
    ) -> float:
        """The value drop an iteration from offset ``before`` adding ``bonus`` asks of the
        converged trigger: ``bonus / (1 - gamma)``, or with its ``value_drop="horizon"``
        what the terminal value in force implies over the mean episode length so far."""
        if self.value_drop != "horizon":
            return bonus / (1.0 - gamma)
        length = frames / episodes if episodes else float(frames)
        return iteration_value_drop(
            bonus,
            gamma,
            length,
            terminal_charge(self.reward_offset, before),
            terminal_charge(self.reward_offset, before + bonus),
        )

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "next_check": self.next_check,
            "optimism": self.optimism.state_dict(),
        }
        if self.owns_probe:  # else the trigger's state holds it
            out["probe"] = self.probe.state_dict()
        return out

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.next_check = int(state_dict.get("next_check", 0))
        self.optimism.load_state_dict(state_dict.get("optimism"))
        if "probe" in state_dict:
            self.probe.load_state_dict(state_dict["probe"])


def find_converged(trigger: Trigger) -> ConvergedTrigger | GreedyTDTrigger | None:
    """The trigger that takes the controller's convergence measurements
    (:class:`~torchrl_coin.coin.ConvergedTrigger` or :class:`~torchrl_coin.coin.GreedyTDTrigger`)
    in ``trigger`` (itself, or inside
    :class:`~torchrl_coin.coin.AllOf` / :class:`~torchrl_coin.coin.AnyOf` /
    :class:`~torchrl_coin.coin.OneShotTrigger`, depth first); ``None`` if there is none.

    Examples:
        >>> from torchrl_coin.coin import AllOf, ScheduleTrigger
        >>> from torchrl_coin.coin.convergence import ConvergedTrigger
        >>> inner = ConvergedTrigger(check_every=50)
        >>> find_converged(AllOf(ScheduleTrigger(3), inner)) is inner
        True
    """
    stack = [trigger]
    while stack:
        t = stack.pop(0)
        if isinstance(t, (ConvergedTrigger, GreedyTDTrigger)):
            return t
        if isinstance(t, _Composite):
            stack.extend(t.triggers)
        elif isinstance(t, OneShotTrigger):
            stack.append(t.trigger)
    return None
