"""The non-stationary bridge with a switch after a number of env steps (for DQN budgets)."""

from __future__ import annotations

from typing import Any

import torch

from torchrl_coin.envs.bridge import BridgeEnv

__all__ = ["StepSwitchBridgeEnv"]


class _Counter:
    """Mutable step count outside ``nn.Module.__setattr__`` (kept off the hot path)."""

    __slots__ = ("steps",)

    def __init__(self) -> None:
        self.steps = 0


class StepSwitchBridgeEnv(BridgeEnv):
    """:class:`BridgeEnv` that switches to the changed layout after ``switch_at_step`` env steps.

    DQN budgets are counted in env steps, not episodes, so "the goal changes half-way
    through the budget" is a step count. The first ``switch_at_step`` calls of
    :meth:`~BridgeEnv.step` run in the stationary layout (Figure 1a: best return +30);
    from step ``switch_at_step`` on (0-based) every copy is in the changed layout
    (Figure 1b: a path leaves the bridge downwards at column ``H - 3`` to a new
    terminal goal worth +40). The switch may fall mid-episode: the bridge row is the
    same in both layouts and the agent can only be on it before the switch, so the
    episode continues from where it is. One call of ``step`` counts one step for
    every copy of a batched env.

    Everything else (arguments, specs, observations ``"state"`` and one-hot
    ``"observation"``, seeding) is :class:`BridgeEnv`'s; ``switch_at_episode`` and
    ``nonstationary=True`` are not accepted here (one switch rule per env).

    Args:
        H (int, optional): columns, odd and at least 5. Defaults to 7 (the paper's
            non-stationary bridge).

    Keyword Args:
        switch_at_step (int): env steps before the switch, ``>= 0``.
        **kwargs: :class:`BridgeEnv`'s keyword arguments (``slip_prob``,
            ``step_reward``, ``batch_size``, ``seed``, ``device``).

    Examples:
        >>> import torch
        >>> from torchrl_coin.envs import RIGHT, StepSwitchBridgeEnv
        >>> env = StepSwitchBridgeEnv(switch_at_step=2, seed=0)
        >>> td = env.reset()
        >>> td["action"] = torch.tensor(RIGHT)
        >>> td = env.step(td)
        >>> bool(env.switched), env.steps_taken
        (False, 1)
        >>> td = env.step(td["next"].set("action", torch.tensor(RIGHT)))
        >>> bool(env.switched), env.steps_taken
        (True, 2)
    """

    def __init__(self, H: int = 7, *, switch_at_step: int, **kwargs: Any) -> None:
        for bad in ("switch_at_episode", "nonstationary"):
            if kwargs.get(bad) not in (None, False):
                raise ValueError(
                    f"StepSwitchBridgeEnv: {bad}={kwargs[bad]!r} is not accepted: this env "
                    "starts in the stationary layout and switches after switch_at_step env "
                    "steps; use BridgeEnv for an episode-count or a fixed layout."
                )
            kwargs.pop(bad, None)
        if (
            isinstance(switch_at_step, bool)
            or not isinstance(switch_at_step, int)
            or switch_at_step < 0
        ):
            raise ValueError(
                "StepSwitchBridgeEnv: switch_at_step must be an integer >= 0 (env steps in "
                f"the stationary layout before the switch), got {switch_at_step!r}."
            )
        super().__init__(H, **kwargs)
        self.switch_at_step = switch_at_step
        self._count = _Counter()
        if switch_at_step == 0:
            self.switch_layout()

    @property
    def steps_taken(self) -> int:
        """Env steps taken so far (calls of ``step``)."""
        return self._count.steps

    @property
    def switched(self) -> bool:
        """Whether the changed layout is in force (``steps_taken >= switch_at_step``)."""
        return self._count.steps >= self.switch_at_step

    def step_tensors(
        self, action: torch.Tensor, *, validate: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        out = super().step_tensors(action, validate=validate)
        self._count.steps += 1
        if self._count.steps == self.switch_at_step:
            self.switch_layout()
        return out
