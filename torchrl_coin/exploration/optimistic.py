"""Optimistic initialization for tabular Q-learning: a Q-table that starts high."""

from __future__ import annotations

import math

from torchrl_coin.tabular.qtable import QTable

__all__ = ["optimistic_q_table"]


def optimistic_q_table(
    num_states: int,
    num_actions: int,
    value: float,
    *,
    copies: int | None = None,
) -> QTable:
    """A :class:`~torchrl_coin.tabular.QTable` with every entry at ``value`` (Table 1, C3).

    Act greedily with it (``QValueModule``, no epsilon). ``value`` must be at least
    the largest achievable return to be optimistic: for an episodic task whose only
    non-zero reward is a terminal one (the bridge), the largest terminal reward
    (30 on the stationary bridge) bounds every ``Q*``; for a task with reward up to
    ``r_max`` on every step, ``r_max / (1 - gamma)``.

    Examples:
        >>> q = optimistic_q_table(4, 2, 30.0, copies=3)
        >>> q.table.shape, q.table.min().item()
        (torch.Size([3, 4, 2]), 30.0)
    """
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"optimistic_q_table: value must be finite, got {value!r}.")
    return QTable(num_states, num_actions, copies=copies, init_value=value)
