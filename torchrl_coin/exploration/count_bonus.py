"""Count-based intrinsic reward ``beta / sqrt(N(s, a))``: "curious" epsilon-greedy (Section 4.3.1)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_coin._typing import module_keys
from torchrl_coin.exploration._common import check_finite, check_positive_int

__all__ = ["CountBonus"]


class CountBonus(TensorDictModuleBase):
    """Adds the count-based intrinsic reward ``beta / sqrt(N(s, a))`` to the reward.

    The tabular form of Bellemare et al.'s count-based bonus, which the paper
    combines with epsilon-greedy acting ("Curious epsilon-greedy", Section 4.3.1):
    run it on each collected transition before the Q-learning update, and act
    with TorchRL's ``EGreedyModule`` (or :func:`~torchrl_coin.exploration.egreedy_action`).
    ``N(s, a)`` counts the transition being rewarded (so the first visit earns
    ``beta``); the counts are a buffer (``counts``), visitation tracking in the
    sense of Table 1.

    ``forward`` reads ``state_key`` and ``action_key`` (an index, or one-hot) of a
    transition tensordict, counts the pairs, and writes ``reward + bonus`` from
    ``reward_key`` to ``out_key`` (by default the reward is replaced; pass another
    ``out_key`` to keep the extrinsic one).

    Args:
        num_states (int): number of states.
        num_actions (int): number of actions.

    Keyword Args:
        beta (float, optional): bonus scale, >= 0. Defaults to ``1.0``.
        copies (int, optional): independent count tables, one per copy (first batch
            dim). Defaults to ``None`` (one shared table).
        state_key, action_key (NestedKey, optional): Defaults to ``"state"``, ``"action"``.
        reward_key (NestedKey, optional): Defaults to ``("next", "reward")``.
        out_key (NestedKey, optional): Defaults to ``reward_key``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> cb = CountBonus(2, 2, beta=1.0)
        >>> td = TensorDict({"state": torch.tensor([0, 0, 1]), "action": torch.tensor([1, 1, 0]),
        ...                  "next": {"reward": torch.zeros(3, 1)}}, [3])
        >>> cb(td)["next", "reward"].squeeze(-1)  # 1/sqrt(1), 1/sqrt(2), 1/sqrt(1)
        tensor([1.0000, 0.7071, 1.0000])
    """

    # buffers
    beta: torch.Tensor
    counts: torch.Tensor
    _row_off: torch.Tensor  # made on first use, on the states' device

    def __init__(
        self,
        num_states: int,
        num_actions: int,
        *,
        beta: float = 1.0,
        copies: int | None = None,
        state_key: NestedKey = "state",
        action_key: NestedKey = "action",
        reward_key: NestedKey = ("next", "reward"),
        out_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        check_positive_int("CountBonus", "num_states", num_states)
        check_positive_int("CountBonus", "num_actions", num_actions)
        if copies is not None:
            check_positive_int("CountBonus", "copies", copies)
        self.register_buffer("beta", torch.tensor(check_finite("CountBonus", "beta", beta)))
        self.num_states = num_states
        self.num_actions = num_actions
        self.copies = copies
        self.state_key = state_key
        self.action_key = action_key
        self.reward_key = reward_key
        self.out_key = reward_key if out_key is None else out_key
        self.in_keys = module_keys(state_key, action_key, reward_key)
        self.out_keys = module_keys(self.out_key)
        shape = (num_states, num_actions) if copies is None else (copies, num_states, num_actions)
        self.register_buffer("counts", torch.zeros(shape, dtype=torch.long))

    def bonus(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Counts the pairs ``(state, action)`` (index tensors ``[*B]``) and returns their bonus.

        Pairs repeated within one call are counted in order (the k-th gets ``N + k``).
        """
        s = state.long().reshape(-1)
        a = action.long().reshape(-1)
        if self.copies is not None and s.numel() == self.copies:  # one pair per copy: no repeats
            if not hasattr(self, "_row_off") or self._row_off.device != s.device:
                self._row_off = torch.arange(
                    0, self.copies * self.num_states, self.num_states, device=s.device
                )
            flat_idx = (self._row_off + s) * self.num_actions + a
            counts = self.counts.view(-1)
            counts.index_add_(0, flat_idx, torch.ones_like(flat_idx))
            n = counts[flat_idx]
            return (self.beta * n.to(torch.float32).rsqrt()).reshape(state.shape)
        if self.copies is None:
            flat_idx = s * self.num_actions + a
            counts = self.counts.view(-1)
        else:
            per_copy = s.numel() // self.copies
            if per_copy * self.copies != s.numel():
                raise ValueError(
                    f"CountBonus: with copies={self.copies} the batch must have a multiple of "
                    f"{self.copies} entries, got {s.numel()}."
                )
            c = torch.arange(self.copies, device=s.device).repeat_interleave(per_copy)
            flat_idx = (c * self.num_states + s) * self.num_actions + a
            counts = self.counts.view(-1)
        # rank of each entry among equal pairs in this call (0 for the first)
        order = torch.argsort(flat_idx, stable=True)
        sorted_idx = flat_idx[order]
        first = torch.ones_like(sorted_idx, dtype=torch.bool)
        first[1:] = sorted_idx[1:] != sorted_idx[:-1]
        pos = torch.arange(sorted_idx.numel(), device=s.device)
        start = torch.cummax(torch.where(first, pos, torch.zeros_like(pos)), 0).values
        rank = torch.empty_like(pos)
        rank[order] = pos - start
        n = counts[flat_idx] + rank + 1
        counts.index_put_((flat_idx,), torch.ones_like(flat_idx), accumulate=True)
        return (self.beta / n.to(torch.float32).sqrt()).reshape(state.shape)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = tensordict.get(self.state_key)
        action = tensordict.get(self.action_key)
        reward = tensordict.get(self.reward_key)
        if (
            action.dtype.is_floating_point
            or action.dtype == torch.bool
            or (action.ndim == state.ndim + 1 and action.shape[-1] == self.num_actions)
        ):
            action = action.argmax(-1)
        if state.ndim == tensordict.batch_dims + 1 and state.shape[-1] == 1:
            state = state.squeeze(-1)
        b = self.bonus(state, action)
        tensordict.set(self.out_key, reward + b.reshape(reward.shape).to(reward.dtype))
        return tensordict
