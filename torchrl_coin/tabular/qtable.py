"""A batched Q-table as a TensorDict module: reads ``"state"``, writes ``"action_value"``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_coin._numbers import check_positive_int
from torchrl_coin._typing import module_keys

__all__ = ["QTable"]


class QTable(TensorDictModuleBase):
    """A Q-table ``Q[copy, s, a]`` for tabular Q-learning with TorchRL modules.

    The table is a buffer (no gradients: tabular updates such as
    :func:`~torchrl_coin.tabular.q_learning_update` change it in place), so it is
    in ``state_dict()`` and follows ``.to(device)``. ``forward`` reads the integer
    state at ``in_key`` and writes the row ``Q[s]`` at ``out_key``; put TorchRL's
    ``QValueModule`` after it for the greedy action, and an exploration module
    (``EGreedyModule``, :class:`~torchrl_coin.exploration.BoltzmannModule`, ...)
    after that.

    With ``copies=None`` the table is ``[num_states, num_actions]`` and serves any
    batch of states. With ``copies=C`` it is ``[C, num_states, num_actions]``,
    one independent table per copy of a batched env (e.g. one per seed), and the
    input's first batch dimension must be ``C``: row ``i`` is looked up in table ``i``.

    Args:
        num_states (int): number of states.
        num_actions (int): number of actions.

    Keyword Args:
        copies (int, optional): number of independent tables. Defaults to ``None``.
        init_value (float, optional): initial value of every entry (a high value is
            optimistic initialization). Defaults to ``0.0``.
        in_key (NestedKey, optional): the integer state. Defaults to ``"state"``.
        out_key (NestedKey, optional): Defaults to ``"action_value"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.modules import QValueModule
        >>> from torchrl_coin.tabular import QTable
        >>> q = QTable(3, 2, copies=2)
        >>> q.table[0, 1] = torch.tensor([0.0, 1.0])
        >>> q.table[1, 1] = torch.tensor([5.0, 1.0])
        >>> policy = TensorDictSequential(q, QValueModule(action_space="categorical"))
        >>> td = policy(TensorDict({"state": torch.tensor([1, 1])}, batch_size=[2]))
        >>> td["action"], td["action_value"]
        (tensor([1, 0]), tensor([[0., 1.],
                [5., 1.]]))
    """

    table: torch.Tensor  # buffer

    def __init__(
        self,
        num_states: int,
        num_actions: int,
        *,
        copies: int | None = None,
        init_value: float = 0.0,
        in_key: NestedKey = "state",
        out_key: NestedKey = "action_value",
    ) -> None:
        super().__init__()
        check_positive_int("QTable", "num_states", num_states)
        check_positive_int("QTable", "num_actions", num_actions)
        if copies is not None:
            check_positive_int("QTable", "copies", copies)
        init_value = float(init_value)
        if init_value != init_value or abs(init_value) == float("inf"):
            raise ValueError(f"QTable: init_value must be finite, got {init_value!r}.")
        self.num_states = num_states
        self.num_actions = num_actions
        self.copies = copies
        self.in_keys = module_keys(in_key)
        self.out_keys = module_keys(out_key)
        shape = (num_states, num_actions) if copies is None else (copies, num_states, num_actions)
        self.register_buffer("table", torch.full(shape, init_value))

    @property
    def batched_table(self) -> torch.Tensor:
        """The table as ``[copies, num_states, num_actions]`` (a view; ``copies = 1`` if unbatched)."""
        return self.table if self.copies is not None else self.table.unsqueeze(0)

    def lookup(self, state: torch.Tensor) -> torch.Tensor:
        """``Q[s]`` for integer states: ``[*B] -> [*B, num_actions]``."""
        state = state.long()
        if self.copies is None:
            return self.table[state]
        if state.ndim == 0 or state.shape[0] != self.copies:
            raise ValueError(
                f"QTable: with copies={self.copies} the states' first dim must be {self.copies} "
                f"(one row per copy), got shape {tuple(state.shape)}."
            )
        idx = torch.arange(self.copies, device=state.device).view(-1, *([1] * (state.ndim - 1)))
        return self.table[idx, state]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state = tensordict.get(self.in_keys[0], None)
        if state is None:
            raise KeyError(
                f"QTable: key {self.in_keys[0]!r} not found in the tensordict (keys: "
                f"{sorted(map(str, tensordict.keys()))}); pass in_key=... (BridgeEnv writes 'state')."
            )
        if state.dtype.is_floating_point:
            raise ValueError(
                f"QTable: the state at {self.in_keys[0]!r} must be an integer index, got {state.dtype}."
            )
        if state.ndim == tensordict.batch_dims + 1 and state.shape[-1] == 1:
            state = state.squeeze(-1)
        tensordict.set(self.out_keys[0], self.lookup(state))
        return tensordict

    def extra_repr(self) -> str:
        return f"num_states={self.num_states}, num_actions={self.num_actions}, copies={self.copies}"
