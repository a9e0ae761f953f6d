"""Whether a COIN iteration made anything optimistic: the optimism gap on probe states.

COIN's argument rests on one property: after an iteration, the actions the greedy
policy has not been taking look better than the ones it has. With a Q-table that holds
by construction; with a network, shared features and output biases can lower every
action alike and leave nothing optimistic. :class:`OptimismGap` measures it.

At a reference moment (a COIN iteration) it records, for each probe state ``s``, the
greedy action ``g(s) = argmax_a Q(s, a)`` and a unit (the value drop the iteration asks
for, ``b / (1 - gamma)``). Later it reports

* ``optimism_gap``: the mean over probe states of
  ``(max_{a != g(s)} Q(s, a) - Q(s, g(s))) / unit``: above 0 where an untaken action
  now looks better than the one the policy took;
* ``greedy_changed``: the share of probe states whose greedy action is no longer
  ``g(s)``, i.e. where the greedy policy will try something else.
"""

from __future__ import annotations

import math
from typing import Any

import torch

__all__ = ["OptimismGap", "optimism_gap"]


def optimism_gap(q_values: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Per state: the best value among the actions other than ``reference`` minus the
    value of ``reference`` (``q_values`` ``[N, A]``, ``reference`` ``[N]`` indices).

    Examples:
        >>> import torch
        >>> q = torch.tensor([[1.0, 3.0, 2.0], [0.0, -1.0, 4.0]])
        >>> optimism_gap(q, torch.tensor([1, 1]))
        tensor([-1.,  5.])
    """
    ref = reference.reshape(-1, 1).long()
    taken = q_values.gather(-1, ref).squeeze(-1)
    others = q_values.scatter(-1, ref, float("-inf")).max(-1).values
    return others - taken


class OptimismGap:
    """Tracks the optimism gap of a fixed set of probe states from a reference moment.

    Examples:
        >>> import torch
        >>> gap = OptimismGap()
        >>> gap.mark(torch.tensor([[5.0, 1.0], [2.0, 0.0]]), unit=4.0)
        >>> m = gap.measure(torch.tensor([[1.0, 1.5], [0.0, 0.5]]))  # both greedy values fell
        >>> m["optimism_gap"], m["greedy_changed"]
        (0.125, 1.0)
    """

    def __init__(self) -> None:
        self.reference: torch.Tensor | None = None
        self.unit = math.nan
        self.last: dict[str, float] = {}

    def mark(self, q_values: torch.Tensor, unit: float) -> None:
        """Takes the greedy actions of ``q_values`` ``[N, A]`` as the reference and
        ``unit`` (``> 0``) as the scale of later gaps."""
        if not (math.isfinite(unit) and unit > 0):
            raise ValueError(f"OptimismGap.mark: unit must be a finite number > 0, got {unit!r}.")
        self.reference = q_values.detach().argmax(-1).cpu()
        self.unit = float(unit)
        self.last = {}

    def measure(self, q_values: torch.Tensor) -> dict[str, float]:
        """The gap and the changed share for ``q_values`` of the same probe states
        (empty before :meth:`mark`)."""
        if self.reference is None:
            return {}
        q = q_values.detach().cpu()
        if q.shape[0] != self.reference.shape[0]:
            raise ValueError(
                f"OptimismGap.measure: {q.shape[0]} probe states, the reference has "
                f"{self.reference.shape[0]}; measure the states that were marked."
            )
        gap = optimism_gap(q, self.reference)
        changed = (q.argmax(-1) != self.reference).float().mean()
        # one host read per measurement (every check, not every update)
        values = torch.stack([gap.mean() / self.unit, changed]).tolist()
        self.last = {"optimism_gap": values[0], "greedy_changed": values[1]}
        return dict(self.last)

    def state_dict(self) -> dict[str, Any]:
        return {
            "reference": None if self.reference is None else self.reference.clone(),
            "unit": self.unit,
            "last": dict(self.last),
        }

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        state = state or {}
        ref = state.get("reference")
        self.reference = None if ref is None else torch.as_tensor(ref).long()
        self.unit = float(state.get("unit", math.nan))
        self.last = dict(state.get("last", {}))
