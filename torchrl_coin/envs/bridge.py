"""The bridge-crossing MDP of the COIN paper (Figure 1) as a batched TorchRL environment."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, OneHot, Unbounded
from torchrl.envs import EnvBase

__all__ = [
    "ACTION_NAMES",
    "DOWN",
    "FALL_REWARD",
    "LEFT",
    "NEW_GOAL_REWARD",
    "NUM_ACTIONS",
    "OPTIMAL_GOAL_REWARD",
    "RIGHT",
    "SUBOPTIMAL_GOAL_REWARD",
    "UP",
    "BridgeEnv",
    "layout_kinds",
    "start_column",
]

from torchrl_coin.envs._bridge_dynamics import BridgeDynamics
from torchrl_coin.envs.bridge_layout import (  # the layout, in one place
    _KIND_CHAR,
    ACTION_NAMES,
    DOWN,
    FALL_REWARD,
    LEFT,
    NEW_GOAL_REWARD,
    NUM_ACTIONS,
    NUM_ROWS,
    OPTIMAL_GOAL_REWARD,
    RIGHT,
    SUBOPTIMAL_GOAL_REWARD,
    UP,
    layout_kinds,
    start_column,
)


class BridgeEnv(EnvBase):
    """The bridge-crossing problem (COIN paper, Figure 1), batched, in pure torch.

    ## Description
    A gridworld with a narrow bridge. The agent starts on the bridge, nearer its
    left end (a suboptimal goal worth +10) than its right end (the optimal goal,
    +30); every step off the bridge is a terminal fall (-10). Sampling-based
    exploration rarely walks the long way to the optimal goal; this is the paper's
    motivating example for curiosity and for COIN.

    The grid always has 4 rows and ``H`` columns (rows top to bottom, 0-based):

    * row 0: holes;
    * row 1: the bridge: the +10 goal at column 0, floor, the +30 goal at column ``H - 1``;
    * rows 2 and 3: holes in the stationary layout (Figure 1a). Row 2 plays the
      bottom row of the paper's 3-row grid: stepping down from the bridge is a
      fall, exactly as there, and row 3 can never be reached, so for the agent
      the stationary layout *is* the 3 x H bridge;
    * the changed layout (Figure 1b) opens a path: rows 2 and 3 at column
      ``H - 3`` and row 3 at column ``H - 2`` become floor, and row 3 column
      ``H - 1`` is a new terminal goal worth +40. For ``H = 7`` this is the
      reference layout ``HHHHHHH / GFSFFFG / HHHHFHH / HHHHFFG``; for other ``H``
      the same shape is placed at the right end (path down from column ``H - 3``).

    The 4-row grid is used for every layout so that the observation spec and the
    size of a Q-table do not change when the layout switches.

    Many independent copies run in one env (``batch_size``); each has its own
    position, layout, episode count and random stream.

    ## Action Space
    ``Categorical(4)`` integer actions, shape ``[*batch_size]``: 0 up (:data:`UP`),
    1 down (:data:`DOWN`), 2 left (:data:`LEFT`), 3 right (:data:`RIGHT`).
    A move off the grid (only possible downwards from row 3 in the changed
    layout; the ends of the bridge are terminal) leaves the agent in place and
    gives ``step_reward``. Actions outside ``0..3`` raise a ``ValueError``.

    Slip (``slip_prob > 0``, the paper's stochastic variant uses 0.01): with
    probability ``slip_prob`` the intended action is replaced by one of the
    *other* three actions, chosen uniformly; so ``slip_prob`` is exactly the rate
    at which the executed move differs from the intended one.

    ## Observation Space
    ``"state"``: the cell index ``row * H + column``, an int64 of shape
    ``[*batch_size]`` (``Categorical(4 * H)``). ``"observation"``: the same cell
    one-hot, float32 of shape ``[*batch_size, 4 * H]``.

    ## Starting State
    Fixed: the bridge row at 0-based column ``(H - 1) // 2 - 1`` (the paper's
    ``floor((H - 1) / 2)`` counted from 1): column 2 for ``H = 7``, 6 for ``H = 15``,
    14 for ``H = 31``.

    ## Reward
    Entering a hole: -10; the left goal: +10; the right goal: +30; the new goal
    (changed layout): +40. Every other step: ``step_reward`` (0 by default, as in
    the paper; the authors' code used -1). Reward shape ``[*batch_size, 1]``.

    ## Episode End
    The episode terminates (``terminated`` and ``done`` true) when the agent enters
    a hole or a goal. The env has no time limit of its own: add TorchRL's
    ``StepCounter(max_steps)`` transform, which truncates. Stepping a copy that is
    done without resetting it leaves it in its terminal cell (reward 0, terminated).

    ## Arguments
    ``BridgeEnv(H=15, *, slip_prob=0.0, step_reward=0.0, nonstationary=False,
    batch_size=None, seed=None, switch_at_episode=None)``

    Args:
        H (int, optional): number of columns, odd and at least 5. Defaults to 15.

    Keyword Args:
        slip_prob (float or torch.Tensor, optional): probability of a slip, in ``[0, 1]``;
            a tensor of shape ``batch_size`` gives each copy its own (e.g. deterministic
            and stochastic runs in one env). Defaults to 0.
        step_reward (float, optional): reward of a non-terminal step. Defaults to 0.
        nonstationary (bool, optional): use the changed layout (Figure 1b) from the
            first reset. Defaults to ``False``.
        batch_size (int or torch.Size, optional): number (shape) of independent
            copies. ``None`` (default) is one unbatched copy.
        seed (int, optional): seed of the random streams (see :meth:`set_seed`).
            ``None`` draws one from torch's global generator.
        switch_at_episode (int, optional): each copy switches to the changed layout
            once it has completed this many episodes (counted per copy; episode
            ``switch_at_episode + 1`` is the first in the changed layout).
            Defaults to ``None`` (no automatic switch). :meth:`switch_layout`
            switches on demand.
        device (torch.device, optional): Defaults to CPU.

    Random streams: copy ``i`` (in flattened batch order) draws from its own
    ``torch.Generator`` seeded from ``(seed, i)``, two uniforms per step (slip or
    not, which other action), drawn in blocks of 1024 steps. So copies are independent, and copy ``i``'s trajectory for given
    actions depends only on ``seed`` and ``i``, not on the number of copies.
    Envs without slips (``slip_prob == 0`` everywhere) draw nothing.

    Examples:
        >>> import torch
        >>> from torchrl_coin.envs import BridgeEnv, RIGHT
        >>> env = BridgeEnv(7, batch_size=2, seed=0)
        >>> td = env.reset()
        >>> td["state"]  # row 1, column 2
        tensor([9, 9])
        >>> td["action"] = torch.tensor([RIGHT, 0])
        >>> out = env.step(td)["next"]
        >>> out["state"], out["reward"].squeeze(-1), out["done"].squeeze(-1)
        (tensor([10,  2]), tensor([  0., -10.]), tensor([False,  True]))
        >>> print(env.render(0))
        HHHHHHH
        gFSAFFG
        HHHHHHH
        HHHHHHH
    """

    batch_locked = True

    def __init__(
        self,
        H: int = 15,
        *,
        slip_prob: float = 0.0,
        step_reward: float = 0.0,
        nonstationary: bool = False,
        batch_size: int | Sequence[int] | torch.Size | None = None,
        seed: int | None = None,
        switch_at_episode: int | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        if isinstance(H, bool) or not isinstance(H, int) or H < 5 or H % 2 == 0:
            raise ValueError(
                f"BridgeEnv: H must be an odd integer >= 5 (the paper uses 7, 15, 31), got {H!r}."
            )
        try:
            slip = torch.as_tensor(slip_prob, dtype=torch.float32)
        except (TypeError, ValueError, RuntimeError):
            slip = torch.tensor(float("nan"))
        if slip.isnan().any() or not bool(((slip >= 0) & (slip <= 1)).all()):
            raise ValueError(
                f"BridgeEnv: slip_prob must be a probability in [0, 1] (or a tensor of them, one "
                f"per copy), got {slip_prob!r}."
            )
        try:
            step_r = float(step_reward)
        except (TypeError, ValueError):
            step_r = float("nan")
        if step_r != step_r or step_r in (float("inf"), float("-inf")):
            raise ValueError(
                f"BridgeEnv: step_reward must be a finite number, got {step_reward!r}."
            )
        if switch_at_episode is not None and (
            isinstance(switch_at_episode, bool)
            or not isinstance(switch_at_episode, int)
            or switch_at_episode < 0
        ):
            raise ValueError(
                "BridgeEnv: switch_at_episode must be None or an integer >= 0 (episodes per "
                f"copy before the layout changes), got {switch_at_episode!r}."
            )
        if batch_size is None:
            bs = torch.Size([])
        elif isinstance(batch_size, bool):
            # torch.Size(True) raises this too, less clearly
            raise TypeError(
                f"BridgeEnv: batch_size must be an int or a sequence of ints, got {batch_size!r}."
            )
        elif isinstance(batch_size, int):
            bs = torch.Size([batch_size])
        else:
            bs = torch.Size(batch_size)
        if any(int(d) < 1 for d in bs):
            raise ValueError(f"BridgeEnv: batch_size must have dims >= 1, got {batch_size!r}.")
        super().__init__(device=device, batch_size=bs)
        self.H = H
        if slip.ndim == 0:
            self.slip_prob: float | torch.Tensor = float(slip)
        else:
            if slip.shape != bs:
                raise ValueError(
                    f"BridgeEnv: a per-copy slip_prob must have shape batch_size={tuple(bs)}, "
                    f"got {tuple(slip.shape)}."
                )
            self.slip_prob = slip.clone()
        self.step_reward = step_r
        self.nonstationary = bool(nonstationary)
        self.switch_at_episode = switch_at_episode
        # tables and per-step state live in a plain object: nn.Module.__setattr__ is slow
        self._dynamics = BridgeDynamics(
            H,
            slip=slip,
            step_reward=step_r,
            nonstationary=self.nonstationary,
            batch_size=bs,
            device=self.device,
        )
        self.num_cells = self._dynamics.num_cells
        self.num_actions = NUM_ACTIONS
        self.start_state = self._dynamics.start_state
        self.num_copies = self._dynamics.num_copies
        self._make_specs()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        bs = self.batch_size
        self.observation_spec = Composite(
            state=Categorical(self.num_cells, shape=bs, dtype=torch.int64),
            observation=OneHot(self.num_cells, shape=(*bs, self.num_cells), dtype=torch.float32),
            shape=bs,
        )
        self.action_spec = Categorical(NUM_ACTIONS, shape=bs, dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*bs, 1), dtype=torch.bool),
            terminated=Categorical(2, shape=(*bs, 1), dtype=torch.bool),
            shape=bs,
        )

    # ------------------------------------------------------------------ seeds
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self._seed = int(seed)
        self._dynamics.seed(seed)

    # -------------------------------------------------------------- dynamics
    def step_tensors(
        self, action: torch.Tensor, *, validate: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Advances every copy by one step; the tensor core of :meth:`step`.

        Args:
            action (torch.Tensor): integer actions of shape ``[*batch_size]``
                (or ``[*batch_size, 1]``).

        Keyword Args:
            validate (bool, optional): check dtype, shape and range of the actions
                (``ValueError`` otherwise). ``False`` skips the checks (and their
                device synchronisation) for callers whose actions are known to be
                int64 indices in ``0..3`` of shape ``[*batch_size]``. Defaults to ``True``.

        Returns:
            ``(state, reward, terminated)``, each of shape ``[*batch_size]``.
        """
        return self._dynamics.step(action, validate=validate)

    def reset_tensors(self, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Resets the copies where ``mask`` is true (all if ``None``); the core of :meth:`reset`.

        Counts a completed episode for every reset copy that had started one, and
        applies ``switch_at_episode``. Returns the states ``[*batch_size]`` (the
        start state for reset copies, the current state for the others).
        """
        return self._dynamics.reset(mask, switch_at_episode=self.switch_at_episode)

    def switch_layout(self) -> None:
        """Switches every copy to the changed layout (Figure 1b) now.

        The bridge row is the same in both layouts, so a copy in mid-episode
        continues from where it is.
        """
        self._dynamics.switch_layout()

    @property
    def layout_changed(self) -> torch.Tensor:
        """Bool ``[*batch_size]``: whether each copy is in the changed layout."""
        return self._dynamics.state.changed.reshape(self.batch_size).clone()

    @property
    def episodes(self) -> torch.Tensor:
        """Completed episodes per copy (counted at each reset after the first), ``[*batch_size]``."""
        return self._dynamics.state.episodes.reshape(self.batch_size).clone()

    @property
    def seed(self) -> int:
        """The seed last given to :meth:`set_seed`."""
        return self._seed

    # ---------------------------------------------------------- TorchRL API
    def _obs(self, state: torch.Tensor) -> dict[str, torch.Tensor]:
        one_hot = torch.nn.functional.one_hot(state, self.num_cells).to(torch.float32)
        return {"state": state, "observation": one_hot}

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        state, reward, terminated = self.step_tensors(tensordict.get("action"))
        terminated = terminated.unsqueeze(-1)
        return TensorDict(
            {
                **self._obs(state),
                "reward": reward.unsqueeze(-1),
                "done": terminated.clone(),
                "terminated": terminated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
        state = self.reset_tensors(mask)
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {**self._obs(state), "done": done, "terminated": done.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    # -------------------------------------------------------------- render
    def render(self, copy: int = 0) -> str:
        """A text picture of copy ``copy``'s grid (rows top to bottom) with the agent ``A``.

        ``H`` hole, ``F`` floor, ``S`` start, ``g`` the +10 goal, ``G`` the +30 goal,
        ``B`` the +40 goal of the changed layout.
        """
        if not (0 <= copy < self.num_copies):
            raise ValueError(
                f"BridgeEnv.render: copy must be in 0..{self.num_copies - 1}, got {copy!r}."
            )
        layout = int(self._dynamics.state.changed[copy])
        agent = int(self._dynamics.state.cell[copy])
        rows = []
        for r in range(NUM_ROWS):
            chars = []
            for c in range(self.H):
                s = r * self.H + c
                if s == agent:
                    chars.append("A")
                elif s == self.start_state:
                    chars.append("S")
                else:
                    chars.append(_KIND_CHAR[int(self._dynamics.kinds[layout, s])])
            rows.append("".join(chars))
        return "\n".join(rows)

    def cell(self, row: int, column: int) -> int:
        """The state index of a cell, ``row * H + column``."""
        if not (0 <= row < NUM_ROWS and 0 <= column < self.H):
            raise ValueError(
                f"BridgeEnv.cell: (row, column) must be in [0, {NUM_ROWS}) x [0, {self.H}), "
                f"got ({row}, {column})."
            )
        return row * self.H + column
