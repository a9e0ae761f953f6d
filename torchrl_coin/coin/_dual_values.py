"""How :class:`~torchrl_coin.DualCOIN` reads the value network: Q-values of visited
states (``S_eta``) and the converged trigger's probe measurements."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from torchrl_coin.coin._dual_attributes import DualAttributes
from torchrl_coin.coin.combinators import OneShotTrigger, _Composite
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.greedy_td import GreedyTDTrigger, online_bootstrap
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.coin.value_drop import iteration_value_drop, terminal_charge

__all__ = ["ValueReadout", "find_converged"]


class ValueReadout(DualAttributes):
    """Q-values of stored states for the bonus rules, and the probe value and recent TD
    error for the converged trigger.

    A mixin of :class:`~torchrl_coin.DualCOIN`, which holds ``value_network``,
    ``replay_buffer``, ``generator``, ``num_states``, ``probe`` and ``loss_module``.
    """

    def probe_value(self) -> float | None:
        """Mean of ``max_a Q(s, a)`` over a fixed probe set of visited states (drawn once)."""
        q = self._probe_q()
        return None if q is None else float(q.max(-1).values.mean())

    def recent_td_error(self) -> float | None:
        """Mean ``|TD error|`` of the last collected transitions, with the current offset.

        With a ``loss_module``, the loss is run (without gradients) on those transitions,
        their rewards shifted by the ``RewardOffset``; without one, the mean of the last
        100 TD errors reported to :meth:`observe_loss` stands in.
        """
        if self.loss_module is not None and self._bootstrap == "online":
            with online_bootstrap(self.loss_module):
                return self.probe.recent_td_error(
                    self.loss_module, self.reward_offset, self.keys.td_error
                )
        return self.probe.recent_td_error(self.loss_module, self.reward_offset, self.keys.td_error)

    def _measure_convergence(self) -> None:
        if self.frames < self._next_check or self.updates == 0:
            return
        self._next_check = self.frames + self._check_every
        self._measure_optimism()
        self.trigger.observe_convergence(
            updates=self.updates,
            probe_value=self.probe_value(),
            td_error=self.recent_td_error(),
            reward_scale=self.scale.reward_scale,
            value_scale=self.scale.value_scale(self.gamma, self.scale_basis),
        )

    def _probe_q(self) -> torch.Tensor | None:
        """Q-values ``[N, A]`` of the probe set (drawn on first use; ``None`` if it cannot be)."""
        if self.value_network is None:
            return None
        if self.probe.states is None:
            states = self.sample_states(self.probe.size)
            if states is None:
                return None
            self.probe.set_states(states, getattr(self.value_network, "in_keys", None))
        probe_states = self.probe.states
        return None if probe_states is None else self._forward_q(probe_states.clone())

    def _measure_optimism(self) -> None:
        """Measures the optimism gap of the probe set since the last iteration."""
        if self.optimism.reference is None:
            return
        q = self._probe_q()
        if q is not None:
            self.optimism.measure(q)

    def _mark_optimism(self, bonus: float) -> None:
        """Takes the probe set's greedy actions at an iteration as the optimism reference."""
        q = self._probe_q()
        if q is not None and bonus > 0:
            self.optimism.mark(q, bonus / (1.0 - self.gamma))
            self.optimism.measure(q)  # at the iteration: no greedy action changed yet

    def _iteration_drop(self, before: float, bonus: float) -> float:
        """The value drop an iteration from offset ``before`` adding ``bonus`` asks of the
        converged trigger: ``bonus / (1 - gamma)``, or with its ``value_drop="horizon"``
        what the terminal value in force implies over the mean episode length so far."""
        if self._value_drop != "horizon":
            return bonus / (1.0 - self.gamma)
        length = self.frames / self.episodes if self.episodes else float(self.frames)
        return iteration_value_drop(
            bonus,
            self.gamma,
            length,
            terminal_charge(self.reward_offset, before),
            terminal_charge(self.reward_offset, before + bonus),
        )

    def sample_states(self, num_states: int | None = None) -> TensorDictBase | None:
        """Stored transitions for ``S_eta``: all of them when the buffer holds at most
        ``num_states``, else a uniform sample drawn with the controller's generator;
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
        """Q-values ``[N, num_actions]`` of a sample of visited states (``None`` if the buffer is empty)."""
        states = self.sample_states()
        if states is None or self.value_network is None:
            return None
        in_keys = getattr(self.value_network, "in_keys", None)
        if in_keys:
            states = states.select(*in_keys, strict=False)
        return self._forward_q(states)

    def _forward_q(self, states: TensorDictBase) -> torch.Tensor:
        device = next(iter(self.value_network.parameters()), torch.empty(0)).device
        states = states.to(device)
        with torch.no_grad():
            out = self.value_network(states)
        q = out.get(self.keys.action_value, None)
        if q is None:
            raise KeyError(
                f"DualCOIN: the value network wrote no {self.keys.action_value!r}; pass "
                "keys=COINKeys(action_value=...) (QValueActor writes 'action_value')."
            )
        return q.reshape(-1, q.shape[-1])

    @staticmethod
    def value_scale(q_values: torch.Tensor | None) -> float | None:
        """Mean of ``|max_a Q(s, a)|`` over the sampled states: what TD errors are compared with."""
        if q_values is None or q_values.numel() == 0:
            return None
        return float(q_values.max(-1).values.abs().mean())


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
