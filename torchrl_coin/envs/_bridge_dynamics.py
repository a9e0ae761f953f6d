"""The bridge's batched dynamics on plain tensors: transition tables, the copies' state, slips.

Private: :class:`~torchrl_coin.envs.BridgeEnv` is the TorchRL face (specs, tensordicts,
rendering) of one :class:`BridgeDynamics`, which holds everything that changes per step.
"""

from __future__ import annotations

import torch

from torchrl_coin.envs.bridge_layout import (
    _BLOCK,
    _FLOOR,
    _KIND_REWARD,
    BRIDGE_ROW,
    MOVES,
    NUM_ACTIONS,
    NUM_ROWS,
    _mix64,
    layout_kinds,
    start_column,
)

__all__ = ["BridgeDynamics", "build_tables"]


class _CopyState:
    """The copies' mutable state (positions, layouts, episode counts, random block)."""

    __slots__ = (
        "all_started",
        "block",
        "block_pos",
        "cell",
        "cell_off",
        "changed",
        "episodes",
        "pair_off",
        "started",
    )

    all_started: bool  # every copy has been reset at least once
    block: torch.Tensor  # slip offsets drawn ahead, one row per copy
    block_pos: int  # the next column of ``block``
    cell: torch.Tensor
    cell_off: torch.Tensor
    changed: torch.Tensor
    episodes: torch.Tensor
    pair_off: torch.Tensor
    started: torch.Tensor


def build_tables(
    H: int, step_reward: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The next cell, reward and terminal flag of every (layout, cell, action) of the 4 x H grid.

    Layout 0 is the stationary grid, 1 the changed one. Terminal cells are absorbing
    (reward 0); a move off the grid stays in place.

    Returns:
        ``(next, reward, terminal, kinds)``: ``next`` and ``reward`` of shape
        ``[2, 4 * H, 4]``, ``terminal`` and the cell ``kinds`` of shape ``[2, 4 * H]``.

    Examples:
        >>> nxt, reward, terminal, kinds = build_tables(7, step_reward=0.0)
        >>> cell, right, up = 9, 3, 0  # row 1, column 2
        >>> int(nxt[0, cell, right]), float(reward[0, cell, up]), bool(terminal[0, cell - 7])
        (10, -10.0, True)
    """
    n = NUM_ROWS * H
    nxt = torch.zeros(2, n, NUM_ACTIONS, dtype=torch.long)
    rew = torch.zeros(2, n, NUM_ACTIONS)
    term = torch.zeros(2, n, dtype=torch.bool)
    kinds = torch.zeros(2, n, dtype=torch.long)
    for layout in (0, 1):
        grid = layout_kinds(H, changed=bool(layout))
        for r in range(NUM_ROWS):
            for c in range(H):
                s = r * H + c
                kinds[layout, s] = grid[r][c]
                term[layout, s] = grid[r][c] != _FLOOR
        for r in range(NUM_ROWS):
            for c in range(H):
                s = r * H + c
                for a, (dr, dc) in enumerate(MOVES):
                    if term[layout, s]:  # absorbing
                        nxt[layout, s, a] = s
                        continue
                    r2, c2 = r + dr, c + dc
                    if not (0 <= r2 < NUM_ROWS and 0 <= c2 < H):
                        r2, c2 = r, c  # wall: stay in place
                    s2 = r2 * H + c2
                    nxt[layout, s, a] = s2
                    kind = grid[r2][c2]
                    rew[layout, s, a] = _KIND_REWARD.get(kind, step_reward)
    return nxt, rew, term, kinds


class BridgeDynamics:
    """The bridge's copies on plain tensors: :meth:`step`, :meth:`reset` and the layout switch.

    Copies are flattened (copy ``i`` in flattened batch order); inputs and outputs of
    :meth:`step` and :meth:`reset` have the shape ``batch_size``. Arguments are those of
    :class:`~torchrl_coin.envs.BridgeEnv`, already checked; ``slip`` is a float tensor,
    one probability for all copies (0-d) or one per copy (shape ``batch_size``).

    Examples:
        >>> import torch
        >>> dyn = BridgeDynamics(7, slip=torch.tensor(0.0), step_reward=0.0,
        ...                      nonstationary=False, batch_size=torch.Size([2]), device=None)
        >>> dyn.seed(0)
        >>> dyn.reset(None, switch_at_episode=None)
        tensor([9, 9])
        >>> dyn.step(torch.tensor([3, 0]))
        (tensor([10,  2]), tensor([  0., -10.]), tensor([False,  True]))
    """

    def __init__(
        self,
        H: int,
        *,
        slip: torch.Tensor,
        step_reward: float,
        nonstationary: bool,
        batch_size: torch.Size,
        device: torch.device | None,
    ) -> None:
        self.H = H
        self.num_cells = NUM_ROWS * H
        self.start_state = BRIDGE_ROW * H + start_column(H)
        self.batch_size = batch_size
        self.num_copies = int(batch_size.numel())
        self.device = device
        self.slip_col = slip.reshape(1, 1) if slip.ndim == 0 else slip.reshape(-1, 1)
        self.slips = bool((slip > 0).any())
        self.flat_batch = len(batch_size) == 1
        nxt, rew, term, kinds = build_tables(H, step_reward)
        # flat tables: index (layout * num_cells + cell) * 4 + action
        self.next_flat = nxt.reshape(-1).to(device)
        self.reward_flat = rew.reshape(-1).to(device)
        self.terminal_flat = term.reshape(-1).to(device)
        self.kinds = kinds
        c = self.num_copies
        st = self.state = _CopyState()
        st.cell = torch.full((c,), self.start_state, dtype=torch.long, device=device)
        st.changed = torch.full((c,), bool(nonstationary), dtype=torch.bool, device=device)
        st.episodes = torch.zeros(c, dtype=torch.long, device=device)
        st.started = torch.zeros(c, dtype=torch.bool, device=device)
        self.start = torch.full((c,), self.start_state, dtype=torch.long, device=device)
        st.all_started = False
        self.update_layout_offsets()
        self.generators: list[torch.Generator] = []

    def seed(self, seed: int) -> None:
        """Gives copy ``i`` its own CPU generator, seeded from ``(seed, i)`` (splitmix64)."""
        base = int(seed) & ((1 << 64) - 1)
        self.generators = [
            torch.Generator(device="cpu").manual_seed(_mix64(base ^ _mix64(i)))
            for i in range(self.num_copies)
        ]
        self.state.block = torch.empty(self.num_copies, 0, dtype=torch.long)
        self.state.block_pos = 0

    def slip_offsets(self) -> torch.Tensor:
        """This step's action offsets per copy: 0 (no slip) or 1..3 (a slip to another action)."""
        st = self.state
        if st.block_pos >= st.block.shape[1]:
            u = torch.stack([torch.rand(_BLOCK, 2, generator=g) for g in self.generators])
            slip = u[..., 0] < self.slip_col
            offset = 1 + (u[..., 1] * 3).long().clamp_max(2)
            st.block = torch.where(slip, offset, torch.zeros_like(offset)).to(self.device)
            st.block_pos = 0
        off = st.block[:, st.block_pos]
        st.block_pos += 1
        return off

    def update_layout_offsets(self) -> None:
        """Points each copy at its layout's part of the flat tables."""
        changed = self.state.changed.long()
        self.state.cell_off = changed * self.num_cells
        self.state.pair_off = self.state.cell_off * NUM_ACTIONS

    def check_actions(self, action: torch.Tensor) -> torch.Tensor:
        """Flat int64 actions from ``[*batch_size]`` (or ``[*batch_size, 1]``) integers in ``0..3``."""
        a = torch.as_tensor(action, device=self.device)
        if a.dtype.is_floating_point or a.dtype == torch.bool:
            raise ValueError(
                f"BridgeEnv: actions must be integers 0..3 (up, down, left, right), got dtype "
                f"{a.dtype}; use a Categorical action (e.g. QValueModule(action_space="
                "'categorical'))."
            )
        if a.shape != self.batch_size:
            if a.shape == (*self.batch_size, 1):
                a = a.squeeze(-1)
            else:
                raise ValueError(
                    f"BridgeEnv: action shape {tuple(a.shape)} does not match batch_size "
                    f"{tuple(self.batch_size)}; pass one integer action per copy."
                )
        a = a.reshape(-1).long()
        bad = (a < 0) | (a >= NUM_ACTIONS)
        if bool(bad.any()):
            raise ValueError(
                f"BridgeEnv: actions must be in 0..3 (up, down, left, right), got "
                f"{a[bad][0].item()} for copy {int(bad.nonzero()[0])}."
            )
        return a

    def step(
        self, action: torch.Tensor, *, validate: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(state, reward, terminated)`` after one step of every copy (see ``BridgeEnv.step_tensors``)."""
        a = self.check_actions(action) if validate else action.reshape(-1)
        st = self.state
        if self.slips:
            a = (a + self.slip_offsets()) & (NUM_ACTIONS - 1)
        idx = st.pair_off + st.cell * NUM_ACTIONS + a
        nxt = self.next_flat[idx]
        reward = self.reward_flat[idx]
        terminated = self.terminal_flat[st.cell_off + nxt]
        st.cell = nxt
        if self.flat_batch:
            return nxt, reward, terminated
        bs = self.batch_size
        return nxt.reshape(bs), reward.reshape(bs), terminated.reshape(bs)

    def reset(self, mask: torch.Tensor | None, *, switch_at_episode: int | None) -> torch.Tensor:
        """The states after resetting the copies where ``mask`` is true (see ``BridgeEnv.reset_tensors``)."""
        st = self.state
        if mask is None:
            m = torch.ones(self.num_copies, dtype=torch.bool, device=self.device)
        else:
            m = mask.reshape(-1)
            if m.dtype != torch.bool:
                m = m.bool()
            if m.numel() != self.num_copies:
                raise ValueError(
                    f"BridgeEnv: reset mask has {m.numel()} entries, expected one per copy "
                    f"({self.num_copies})."
                )
        if st.all_started:
            st.episodes += m
        else:
            st.episodes += m & st.started
            st.started |= m
            st.all_started = bool(st.started.all())
        if switch_at_episode is not None:
            st.changed |= m & (st.episodes >= switch_at_episode)
            self.update_layout_offsets()
        st.cell = torch.where(m, self.start, st.cell)
        return st.cell if self.flat_batch else st.cell.reshape(self.batch_size)

    def switch_layout(self) -> None:
        """Switches every copy to the changed layout now."""
        self.state.changed.fill_(True)
        self.update_layout_offsets()
