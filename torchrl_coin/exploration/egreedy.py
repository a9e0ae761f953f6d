"""A vectorised epsilon-greedy choice on Q-values, for batched tabular loops.

Epsilon-greedy for users is TorchRL's own ``EGreedyModule`` (after ``QValueModule``).
This function is the fast path that the bridge benchmark uses: it works on a
plain ``[*B, A]`` tensor with an explicit ``torch.Generator`` (so one run's
random stream is reproducible and independent of other runs), and skips the
TensorDict and spec work that ``EGreedyModule`` does per call, which dominates
the cost of a tabular step.
"""

from __future__ import annotations

import torch

__all__ = ["egreedy_action"]


def egreedy_action(
    action_value: torch.Tensor,
    eps: float | torch.Tensor,
    *,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Greedy action (lowest index among ties) replaced, with probability ``eps``,
    by a uniformly random action (which may be the greedy one, as in ``EGreedyModule``).

    Args:
        action_value (torch.Tensor): ``[*B, A]`` Q-values.
        eps (float or torch.Tensor): exploration probability, scalar or ``[*B]``.

    Keyword Args:
        generator (torch.Generator, optional): source of randomness.

    Returns:
        torch.Tensor: int64 action indices ``[*B]``.

    Examples:
        >>> import torch
        >>> q = torch.tensor([[0.0, 1.0, 0.5]]).expand(10000, 3)
        >>> g = torch.Generator().manual_seed(0)
        >>> a = egreedy_action(q, 0.3, generator=g)
        >>> round((a != 1).float().mean().item(), 2)  # 0.3 * 2/3 = 0.2
        0.19
    """
    greedy = action_value.argmax(-1)
    shape = greedy.shape
    u = torch.rand(shape, generator=generator, device=action_value.device)
    rand = torch.randint(
        action_value.shape[-1], shape, generator=generator, device=action_value.device
    )
    return torch.where(u < eps, rand, greedy)
