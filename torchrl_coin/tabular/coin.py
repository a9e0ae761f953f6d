"""Vanilla (tabular) COIN: Algorithm 1 of the paper, batched over copies of a Q-table."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_coin._numbers import check_nonnegative
from torchrl_coin.coin.bonus import VanillaBonus
from torchrl_coin.coin.iteration import COINIteration, QTableTarget
from torchrl_coin.coin.triggers import ScheduleTrigger, TDErrorTrigger, Trigger
from torchrl_coin.tabular.qtable import QTable

__all__ = ["TabularCOIN"]


class TabularCOIN:
    """Vanilla COIN for a (batched) Q-table: ``Q <- Q + b`` at each COIN iteration.

    COIN acts greedily (``QTable`` followed by TorchRL's ``QValueModule``, no
    epsilon) and, at each COIN iteration, makes every value optimistic again by
    adding ``b = max_{s in S_eta} (max_a Q(s, a) - min_a Q(s, a)) + eps_b`` to every
    entry of the table (paper, Algorithm 1 and Section 4.0.1).

    The mechanism is :class:`~torchrl_coin.coin.COINIteration` with a
    :class:`~torchrl_coin.coin.VanillaBonus` and a :class:`~torchrl_coin.coin.QTableTarget`;
    this class only feeds it. Each copy of a batched table ``[copies, S, A]`` has its
    own ``COINIteration`` (own trigger, own iteration count) whose target is that
    copy's slice of the table.

    Trigger (exactly one of):

    * ``every_n_episodes=N``: a fixed schedule (:class:`~torchrl_coin.coin.ScheduleTrigger`),
      an iteration after every ``N`` completed episodes of the copy, as in Figure 2;
    * ``td_threshold=eps``: Definition 5, the largest ``|TD error|`` along the greedy
      trajectories is under ``eps``. COIN acts greedily, so its own episodes are the
      greedy trajectories: the largest ``|TD error|`` of the updates made during each
      episode is passed, at the episode's end, to a
      :class:`~torchrl_coin.coin.TDErrorTrigger` (``reduction="max"``,
      ``relative=False``, ``window=td_window``), which fires when the largest of the
      last ``td_window`` episodes is under ``eps``.

    Iterations happen only at episode ends (in :meth:`step`), so the table does
    not change in the middle of an episode.

    ``S_eta``: with ``states="visited"`` (default), the states in which the copy has
    acted so far, kept as a bool mask ``[copies, num_states]``; with ``"all"``, every
    state. Either way the controller keeps no count of visits, and nothing per
    (state, action) pair (the paper's Table 1: no visitation tracking).

    Args:
        table (QTable or torch.Tensor): the Q-table, ``[copies, S, A]`` or ``[S, A]``;
            changed in place. A view of a larger tensor works.

    Keyword Args:
        eps_b (float, optional): ``eps_b``. Defaults to ``0.1``.
        every_n_episodes (int or sequence of int, optional): fixed schedule period
            (one for all copies, or one per copy).
        td_threshold (float, optional): the threshold ``eps`` of Definition 5.
        td_window (int, optional): episodes in the TD-error window. Defaults to ``1``.
        states (str, optional): ``"visited"`` or ``"all"``. Defaults to ``"visited"``.

    Examples:
        >>> import torch
        >>> from torchrl_coin.tabular import QTable, TabularCOIN
        >>> q = QTable(2, 2, copies=1)
        >>> q.table[0, 0] = torch.tensor([1.0, 3.0])
        >>> coin = TabularCOIN(q, every_n_episodes=1, eps_b=0.1)
        >>> coin.observe(torch.tensor([0]), done=torch.tensor([True]))
        >>> coin.step()  # b = (3 - 1) + 0.1, state 1 was never visited
        tensor([2.1000])
        >>> q.table
        tensor([[[3.1000, 5.1000],
                 [2.1000, 2.1000]]])
    """

    def __init__(
        self,
        table: QTable | torch.Tensor,
        *,
        eps_b: float = 0.1,
        every_n_episodes: int | Sequence[int] | None = None,
        td_threshold: float | None = None,
        td_window: int = 1,
        states: str = "visited",
    ) -> None:
        if isinstance(table, QTable):
            self._module: QTable | None = table
            self._tensor: torch.Tensor | None = None
        elif isinstance(table, torch.Tensor):
            if table.ndim not in (2, 3):
                raise ValueError(
                    "TabularCOIN: table must be [copies, num_states, num_actions] or "
                    f"[num_states, num_actions], got shape {tuple(table.shape)}."
                )
            self._module = None
            self._tensor = table if table.ndim == 3 else table.unsqueeze(0)
        else:
            raise ValueError(
                f"TabularCOIN: table must be a QTable or a tensor, got {type(table).__name__}."
            )
        if (every_n_episodes is None) == (td_threshold is None):
            raise ValueError(
                "TabularCOIN: give exactly one trigger, every_n_episodes=N (fixed schedule) or "
                f"td_threshold=eps (Definition 5); got every_n_episodes={every_n_episodes!r}, "
                f"td_threshold={td_threshold!r}."
            )
        if states not in ("visited", "all"):
            raise ValueError(f"TabularCOIN: states must be 'visited' or 'all', got {states!r}.")
        self.eps_b = check_nonnegative("TabularCOIN", "eps_b", eps_b)
        self.every_n_episodes = every_n_episodes
        self.td_threshold = td_threshold
        self.td_window = td_window
        self.states = states
        copies, num_states, _ = self.table.shape
        self.copies = copies
        self.num_states = num_states
        periods: list[int | None]
        if every_n_episodes is not None and not isinstance(every_n_episodes, int):
            periods = list(every_n_episodes)
            if len(periods) != copies:
                raise ValueError(
                    f"TabularCOIN: every_n_episodes has {len(periods)} periods, expected one "
                    f"per copy ({copies}) or a single integer."
                )
        else:
            periods = [every_n_episodes] * copies
        self.coins = [
            COINIteration(
                self._make_trigger(periods[i]),
                VanillaBonus(self.eps_b),
                QTableTarget(functools.partial(self._copy_table, i)),
            )
            for i in range(copies)
        ]
        self.uses_td_errors = self.coins[0].trigger.uses_td_errors
        dev = self.table.device
        self.visited = torch.zeros(copies, num_states, dtype=torch.bool, device=dev)
        self._row_off = torch.arange(0, copies * num_states, num_states, device=dev)
        self._episode_td = torch.zeros(copies, device=dev)
        self._pending = [False] * copies
        self.episodes = torch.zeros(copies, dtype=torch.long)

    def _make_trigger(self, every: int | None) -> Trigger:
        if every is not None:
            return ScheduleTrigger(every, unit="episodes")
        # __init__ asks for exactly one of every_n_episodes and td_threshold
        assert self.td_threshold is not None
        return TDErrorTrigger(
            self.td_threshold,
            window=self.td_window,
            reduction="max",
            relative=False,
            min_updates_between=self.td_window,
        )

    @property
    def table(self) -> torch.Tensor:
        """The Q-table as ``[copies, num_states, num_actions]``."""
        if self._module is not None:
            return self._module.batched_table
        assert self._tensor is not None  # set when _module is not
        return self._tensor

    @property
    def iterations(self) -> torch.Tensor:
        """COIN iterations performed, per copy."""
        return torch.tensor([c.iterations for c in self.coins])

    @property
    def last_bonus(self) -> torch.Tensor:
        """The last bonus added, per copy (NaN before the first iteration)."""
        return torch.tensor([c.last_bonus for c in self.coins])

    # --------------------------------------------------------------- signals
    def observe(
        self,
        state: torch.Tensor | TensorDictBase,
        td_error: torch.Tensor | None = None,
        done: torch.Tensor | None = None,
        returns: torch.Tensor | None = None,
    ) -> None:
        """Records one step of every copy.

        Args:
            state: the states acted in, one per copy (``[copies]``), or a
                TensorDict with ``"state"``, optionally ``"td_error"``,
                ``("next", "done")`` and ``("next", "episode_reward")``.
            td_error (torch.Tensor, optional): the TD errors of this step's updates,
                one per copy (needed by ``td_threshold``).
            done (torch.Tensor, optional): bool, one per copy: the episode ended
                at this step (terminated or truncated).
            returns (torch.Tensor, optional): the episode returns, one per copy
                (read where ``done``); only reported to the trigger.
        """
        if isinstance(state, TensorDictBase):
            td = state
            state = td.get("state")
            td_error = td.get("td_error", td_error)
            done = td.get(("next", "done"), done)
            returns = td.get(("next", "episode_reward"), returns)
        s = state.reshape(-1)
        if s.numel() != self.copies:
            raise ValueError(
                f"TabularCOIN.observe: expected one state per copy ({self.copies}), got "
                f"{s.numel()}."
            )
        self.visited.view(-1)[self._row_off + s] = True
        if self.uses_td_errors:
            if td_error is None:
                raise ValueError(
                    "TabularCOIN.observe: td_threshold needs the TD errors of the updates; "
                    "pass td_error= (q_learning_update returns them)."
                )
            self._episode_td = torch.maximum(
                self._episode_td, td_error.detach().reshape(-1).abs().to(self._episode_td)
            )
        if done is None:
            return
        d = done.reshape(-1).bool()
        if not bool(d.any()):
            return
        ended = d.nonzero().reshape(-1).tolist()
        rets = returns.reshape(-1) if returns is not None else None
        for i in ended:
            trig = self.coins[i].trigger
            r = rets[i : i + 1] if rets is not None else torch.zeros(1)
            trig.observe_episodes(r)
            if self.uses_td_errors:
                trig.observe_td_errors(self._episode_td[i : i + 1].clone())
            self._pending[i] = True
        self.episodes[ended] += 1
        if self.uses_td_errors:
            self._episode_td[d] = 0.0

    def _copy_table(self, i: int) -> torch.Tensor:
        """Copy ``i``'s Q-table, ``[num_states, num_actions]`` (a view)."""
        return self.table[i]

    def _q_values(self, i: int) -> torch.Tensor:
        q = self.table[i]
        return q if self.states == "all" else q[self.visited[i]]

    def step(self) -> torch.Tensor:
        """Performs a COIN iteration in every copy whose trigger fires.

        Only copies with an episode ended since the last call are asked.

        Returns:
            torch.Tensor: the bonus added per copy, NaN where none was.
        """
        out = torch.full((self.copies,), float("nan"))
        for i, pending in enumerate(self._pending):
            if not pending:
                continue
            self._pending[i] = False
            b = self.coins[i].step(functools.partial(self._q_values, i))
            if b is not None:
                out[i] = b
        return out

    # ----------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """Controller state: per copy, the COIN iteration state; the visited-state mask.

        Holds nothing per (state, action) pair: no visit counts.
        """
        return {
            "coins": [c.state_dict() for c in self.coins],
            "visited": self.visited.clone(),
            "episode_td": self._episode_td.clone(),
            "episodes": self.episodes.clone(),
            "pending": list(self._pending),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        coins = state_dict.get("coins", [])
        if coins and len(coins) != self.copies:
            raise ValueError(
                f"TabularCOIN.load_state_dict: state has {len(coins)} copies, this controller "
                f"{self.copies}."
            )
        for c, sd in zip(self.coins, coins):
            c.load_state_dict(sd)
        visited = state_dict.get("visited")
        if visited is not None:
            if tuple(visited.shape) != tuple(self.visited.shape):
                raise ValueError(
                    f"TabularCOIN.load_state_dict: 'visited' has shape {tuple(visited.shape)}, "
                    f"expected {tuple(self.visited.shape)}."
                )
            self.visited.copy_(visited)
        if "episode_td" in state_dict:
            self._episode_td.copy_(state_dict["episode_td"])
        if "episodes" in state_dict:
            self.episodes.copy_(state_dict["episodes"])
        self._pending = list(state_dict.get("pending", [False] * self.copies))
