"""The bridge's layout: action order, cell kinds, rewards and the grids of Figure 1 (a, b)."""

from __future__ import annotations

__all__ = [
    "ACTION_NAMES",
    "BRIDGE_ROW",
    "DOWN",
    "FALL_REWARD",
    "LEFT",
    "MOVES",
    "NEW_GOAL_REWARD",
    "NUM_ACTIONS",
    "NUM_ROWS",
    "OPTIMAL_GOAL_REWARD",
    "RIGHT",
    "SUBOPTIMAL_GOAL_REWARD",
    "UP",
    "layout_kinds",
    "start_column",
]

# The action order, in one place. ``MOVES[a]`` is the (row, column) change of action ``a``.
UP = 0
DOWN = 1
LEFT = 2
RIGHT = 3
NUM_ACTIONS = 4
ACTION_NAMES = ("up", "down", "left", "right")
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))

#: rewards of the terminal cells (paper, Figure 1)
FALL_REWARD = -10.0
SUBOPTIMAL_GOAL_REWARD = 10.0
OPTIMAL_GOAL_REWARD = 30.0
NEW_GOAL_REWARD = 40.0

#: rows of the grid (always 4, see the class docstring)
NUM_ROWS = 4
BRIDGE_ROW = 1

# cell kinds, for rendering and for the layout tables
_HOLE, _FLOOR, _GOAL_L, _GOAL_R, _GOAL_NEW = 0, 1, 2, 3, 4
_KIND_REWARD = {
    _HOLE: FALL_REWARD,
    _GOAL_L: SUBOPTIMAL_GOAL_REWARD,
    _GOAL_R: OPTIMAL_GOAL_REWARD,
    _GOAL_NEW: NEW_GOAL_REWARD,
}
_KIND_CHAR = {_HOLE: "H", _FLOOR: "F", _GOAL_L: "g", _GOAL_R: "G", _GOAL_NEW: "B"}

# how many steps of per-copy uniforms are drawn at once (see ``BridgeDynamics.slip_offsets``)
_BLOCK = 1024


def _mix64(x: int) -> int:
    """splitmix64 finaliser on Python ints: decorrelates per-copy seeds."""
    mask = (1 << 64) - 1
    x = (x + 0x9E3779B97F4A7C15) & mask
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & mask
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & mask
    return (x ^ (x >> 31)) & mask


def start_column(H: int) -> int:
    """0-based start column: ``floor((H - 1) / 2)`` counted from 1, i.e. ``(H - 1) // 2 - 1``.

    Examples:
        >>> [start_column(h) for h in (7, 15, 31)]
        [2, 6, 14]
    """
    return (H - 1) // 2 - 1


def layout_kinds(H: int, changed: bool) -> list[list[int]]:
    """Cell kinds of the 4 x H grid, rows top to bottom (see :class:`BridgeEnv`)."""
    grid = [[_HOLE] * H for _ in range(NUM_ROWS)]
    grid[BRIDGE_ROW] = [_FLOOR] * H
    grid[BRIDGE_ROW][0] = _GOAL_L
    grid[BRIDGE_ROW][H - 1] = _GOAL_R
    if changed:
        col = H - 3
        grid[2][col] = _FLOOR
        grid[3][col] = _FLOOR
        grid[3][col + 1] = _FLOOR
        grid[3][H - 1] = _GOAL_NEW
    return grid
