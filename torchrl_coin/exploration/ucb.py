"""UCB1 exploration for tabular Q-learning (paper, Section 3), shaped like ``EGreedyModule``."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_coin._typing import module_keys
from torchrl_coin.exploration._common import (
    check_finite,
    check_positive_int,
    resolve_action_spec,
    write_action,
)

__all__ = ["UCBModule", "ucb_action"]


def ucb_action(
    action_value: torch.Tensor,
    counts: torch.Tensor,
    total: torch.Tensor | float,
    c_p: float,
) -> torch.Tensor:
    """``argmax_a Q(s, a) + c_p * sqrt(ln n / N(s, a))``, untried actions (``N = 0``) first.

    Args:
        action_value (torch.Tensor): ``[*B, A]`` Q-values of the current states.
        counts (torch.Tensor): ``[*B, A]`` visit counts ``N(s, a)`` of those states.
        total (torch.Tensor or float): the step count ``n`` (scalar or ``[*B]``),
            at least 1.
        c_p (float): bonus coefficient ``C_p``.

    Returns:
        torch.Tensor: int64 indices ``[*B]``; among untried actions, the lowest index;
        among equal scores, the lowest index.

    Examples:
        >>> import torch
        >>> q = torch.tensor([[1.0, 0.0, 0.5], [1.0, 0.0, 0.5]])
        >>> n = torch.tensor([[3, 0, 2], [10, 1, 10]])
        >>> ucb_action(q, n, 20.0, c_p=1.0)  # row 0: action 1 untried; row 1: 0 + sqrt(ln 20)
        tensor([1, 1])
    """
    n = torch.as_tensor(total, device=action_value.device).to(action_value.dtype)
    if n.ndim > 0:
        n = n.unsqueeze(-1)
    log_n = torch.log(n.clamp_min(1.0))
    # untried actions (N = 0) get an infinite bonus: log_n / 0 = inf (log_n = 0 -> nan: guarded)
    bonus = c_p * torch.sqrt(log_n / counts.to(action_value.dtype))
    score = (action_value + bonus).masked_fill(counts == 0, math.inf)
    return score.argmax(-1)


class UCBModule(TensorDictModuleBase):
    """UCB1 exploration for a tabular agent: ``argmax_a Q(s, a) + C_p sqrt(ln n / N(s, a))``.

    The paper's Section 3 form: ``n`` is the number of steps the agent has taken
    and ``N(s, a)`` the visits of the pair; an action never tried in ``s`` is taken
    first (lowest index first). The module keeps the counts (buffers ``counts``,
    ``[num_states, A]`` or ``[copies, num_states, A]``, and ``total``, per copy):
    this is the visitation tracking of Table 1. It needs an integer state index at
    ``state_key`` (tabular only; UCB for function approximation needs a density
    model and is out of scope).

    Placed after a Q-value module in a ``TensorDictSequential``, as TorchRL's
    ``EGreedyModule``: it reads ``action_value_key`` and ``state_key``, overwrites
    ``action_key`` and counts the chosen pair, only when ``exploration_type()``
    is ``RANDOM`` or unset. Under ``DETERMINISTIC`` the greedy action written
    before it is left as it is and nothing is counted.

    With ``copies=C``, the input's first batch dimension is the copy index (one
    count table and one step count per copy of a batched env); with
    ``copies=None`` every row of the batch shares one table and ``n`` counts all
    rows.

    Args:
        spec (TensorSpec, optional): the action spec (``Categorical``/``OneHot``);
            ``None`` writes int64 indices.
        num_states (int): number of states.
        num_actions (int): number of actions.

    Keyword Args:
        c_p (float, optional): bonus coefficient ``C_p >= 0``. Defaults to ``sqrt(2)``
            (UCB1's constant for rewards in [0, 1]; scale it with your rewards).
        copies (int, optional): number of independent count tables. Defaults to ``None``.
        state_key (NestedKey, optional): Defaults to ``"state"``.
        action_key (NestedKey, optional): Defaults to ``"action"``.
        action_value_key (NestedKey, optional): Defaults to ``"action_value"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.modules import QValueModule
        >>> from torchrl_coin.exploration import UCBModule
        >>> from torchrl_coin.tabular import QTable
        >>> q = QTable(2, 3)
        >>> q.table[0] = torch.tensor([5.0, 0.0, 0.0])
        >>> ucb = UCBModule(None, 2, 3, c_p=1.0)
        >>> policy = TensorDictSequential(q, QValueModule(action_space="categorical"), ucb)
        >>> [policy(TensorDict({"state": torch.tensor(0)}, []))["action"].item() for _ in range(4)]
        [0, 1, 2, 0]
        >>> ucb.counts[0], ucb.total
        (tensor([2, 1, 1]), tensor(4))
    """

    # buffers
    counts: torch.Tensor
    total: torch.Tensor
    _row_off: torch.Tensor  # made on first use, on the states' device

    def __init__(
        self,
        spec: TensorSpec | None,
        num_states: int,
        num_actions: int,
        *,
        c_p: float = math.sqrt(2.0),
        copies: int | None = None,
        state_key: NestedKey = "state",
        action_key: NestedKey = "action",
        action_value_key: NestedKey = "action_value",
    ) -> None:
        super().__init__()
        check_positive_int("UCBModule", "num_states", num_states)
        check_positive_int("UCBModule", "num_actions", num_actions)
        if copies is not None:
            check_positive_int("UCBModule", "copies", copies)
        self.c_p = check_finite("UCBModule", "c_p", c_p)
        self.num_states = num_states
        self.num_actions = num_actions
        self.copies = copies
        self.state_key = state_key
        self.action_key = action_key
        self.action_value_key = action_value_key
        self.in_keys = module_keys(action_value_key, state_key)
        self.out_keys = module_keys(action_key)
        self._spec = resolve_action_spec("UCBModule", spec, action_key)
        shape = (num_states, num_actions) if copies is None else (copies, num_states, num_actions)
        self.register_buffer("counts", torch.zeros(shape, dtype=torch.long))
        self.register_buffer(
            "total", torch.zeros(() if copies is None else (copies,), dtype=torch.long)
        )

    @property
    def spec(self) -> TensorSpec | None:
        return self._spec

    def select(self, action_value: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Chooses the UCB1 actions ``[*B]`` for states ``[*B]`` and counts them."""
        state = state.long()
        if self.copies is None:
            counts = self.counts[state]
            n = self.total + 1
            a = ucb_action(action_value, counts, n, self.c_p)
            self.counts.index_put_(
                (state.reshape(-1), a.reshape(-1)), torch.ones_like(a.reshape(-1)), accumulate=True
            )
            self.total.add_(a.numel())
            return a
        if state.ndim == 0 or state.shape[0] != self.copies:
            raise ValueError(
                f"UCBModule: with copies={self.copies} the states' first dim must be "
                f"{self.copies}, got shape {tuple(state.shape)}."
            )
        if state.ndim == 1:  # one state per copy: flat indices, no per-copy expansion
            if not hasattr(self, "_row_off") or self._row_off.device != state.device:
                self._row_off = torch.arange(
                    0, self.copies * self.num_states, self.num_states, device=state.device
                )
            rows = self._row_off + state
            flat = self.counts.view(-1, self.num_actions)
            a = ucb_action(action_value, flat[rows], self.total + 1, self.c_p)
            self.counts.view(-1).index_add_(0, rows * self.num_actions + a, torch.ones_like(a))
            self.total.add_(1)
            return a
        idx = torch.arange(self.copies, device=state.device).view(-1, *([1] * (state.ndim - 1)))
        idx = idx.expand_as(state)
        counts = self.counts[idx, state]
        per_copy = state[0].numel()
        n = (self.total + 1).view(-1, *([1] * (state.ndim - 1))).expand_as(state)
        a = ucb_action(action_value, counts, n, self.c_p)
        self.counts.index_put_(
            (idx.reshape(-1), state.reshape(-1), a.reshape(-1)),
            torch.ones_like(a.reshape(-1)),
            accumulate=True,
        )
        self.total.add_(per_copy)
        return a

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        q = tensordict.get(self.action_value_key, None)
        state = tensordict.get(self.state_key, None)
        if q is None or state is None:
            missing = self.action_value_key if q is None else self.state_key
            raise KeyError(
                f"UCBModule: key {missing!r} not found; place the module after a Q-value "
                "module and give it an integer state (pass state_key=... / action_value_key=...)."
            )
        if state.dtype.is_floating_point:
            raise ValueError(
                f"UCBModule: the state at {self.state_key!r} must be an integer index (tabular "
                f"UCB), got {state.dtype}."
            )
        if state.ndim == q.ndim and state.shape[-1] == 1:
            state = state.squeeze(-1)
        idx = self.select(q, state)
        tensordict.set(self.action_key, write_action(idx, self._spec, q.shape[-1]))
        return tensordict
