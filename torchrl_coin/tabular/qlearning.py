"""The tabular Q-learning update (paper, Equation 1), batched over copies."""

from __future__ import annotations

import torch

__all__ = ["q_learning_update"]


def q_learning_update(
    table: torch.Tensor,
    state: torch.Tensor,
    action: torch.Tensor,
    reward: torch.Tensor,
    next_state: torch.Tensor,
    terminated: torch.Tensor,
    alpha: float,
    gamma: float,
    *,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """One Q-learning step per copy, in place; returns the TD errors.

    ``Q(s, a) <- Q(s, a) + alpha * (r + gamma * max_a' Q(s', a') * (1 - terminated) - Q(s, a))``
    (Equation 1; a terminated transition does not bootstrap, a truncated one does).

    Args:
        table (torch.Tensor): ``[copies, num_states, num_actions]`` (changed in place),
            or ``[num_states, num_actions]`` for one table.
        state, action, next_state (torch.Tensor): integer tensors with one entry per
            copy (shape ``[copies]`` or ``[copies, 1]``; scalars for one table).
        reward (torch.Tensor): float, one per copy.
        terminated (torch.Tensor): bool, one per copy.
        alpha (float): learning rate in ``(0, 1]``.
        gamma (float): discount factor in ``[0, 1]``.

    Keyword Args:
        mask (torch.Tensor, optional): bool, one per copy; copies where it is false
            are left unchanged (their TD error is still returned).

    Returns:
        torch.Tensor: the TD errors ``[copies]`` (before the update).

    Examples:
        >>> import torch
        >>> q = torch.zeros(2, 3, 2)
        >>> q[:, 1] = torch.tensor([4.0, 2.0])
        >>> td = q_learning_update(q, torch.tensor([0, 0]), torch.tensor([1, 0]),
        ...                        torch.tensor([1.0, 1.0]), torch.tensor([1, 1]),
        ...                        torch.tensor([False, True]), alpha=0.5, gamma=0.5)
        >>> td  # 1 + 0.5 * 4 - 0 and 1 - 0 (terminated)
        tensor([3., 1.])
        >>> q[:, 0]
        tensor([[0.0000, 1.5000],
                [0.5000, 0.0000]])
    """
    if not (0.0 < float(alpha) <= 1.0):
        raise ValueError(f"q_learning_update: alpha must be in (0, 1], got {alpha!r}.")
    if not (0.0 <= float(gamma) <= 1.0):
        raise ValueError(f"q_learning_update: gamma must be in [0, 1], got {gamma!r}.")
    single = table.ndim == 2
    t = table.unsqueeze(0) if single else table
    if t.ndim != 3:
        raise ValueError(
            "q_learning_update: table must be [copies, num_states, num_actions] or "
            f"[num_states, num_actions], got shape {tuple(table.shape)}."
        )
    copies = t.shape[0]

    def flat(x: torch.Tensor, name: str) -> torch.Tensor:
        if isinstance(x, torch.Tensor) and x.shape == (copies,):
            return x
        x = torch.as_tensor(x, device=t.device).reshape(-1)
        if x.numel() != copies:
            raise ValueError(
                f"q_learning_update: {name} must have one entry per copy ({copies}), "
                f"got {x.numel()}."
            )
        return x

    num_states, num_actions = t.shape[1], t.shape[2]
    s = flat(state, "state")
    a = flat(action, "action")
    s2 = flat(next_state, "next_state")
    r = flat(reward, "reward")
    term = flat(terminated, "terminated")
    row_off = torch.arange(0, copies * num_states, num_states, device=t.device)
    rows = t.view(copies * num_states, num_actions) if t.is_contiguous() else None
    if rows is not None:
        sa = (row_off + s) * num_actions + a
        flat_q = rows.view(-1)
        q_sa = flat_q[sa]
        boot = rows[row_off + s2].amax(-1)
    else:  # a strided view of a larger table
        idx = torch.arange(copies, device=t.device)
        q_sa = t[idx, s, a]
        boot = t[idx, s2].amax(-1)
    td = r + gamma * boot.masked_fill(term.bool(), 0.0) - q_sa
    step = alpha * td
    if mask is not None:
        step = step.masked_fill(~flat(mask, "mask").bool(), 0.0)
    if rows is not None:
        flat_q.index_add_(0, sa, step.to(t.dtype))
    else:
        t.index_put_((idx, s, a), step.to(t.dtype), accumulate=True)
    return td if not single else td.reshape(torch.as_tensor(state).shape)
