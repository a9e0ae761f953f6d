"""The reward and return scale observed so far: what optimism is measured against.

Optimism in dual-COIN is ``B / (1 - gamma)`` in value units. An absolute bonus (``eps_b =
0.1``) is 20 times the whole return range of a MiniGrid task (returns at most 1) and
negligible next to LunarLander's hundreds. :class:`RewardScale` keeps the numbers from
which a rule can size the offset against the task instead: the largest absolute reward
and the largest absolute episode return seen so far.

Its :meth:`RewardScale.value_scale` is the reward bound on a discounted value,
``V_max = max |r| / (1 - gamma)`` (the scale of optimistic initialisation), or with
``basis="return"`` the tighter ``min(max |G|, V_max)``: on sparse tasks the returns bound
it (MiniGrid: about 1, where the reward bound says 100), on long dense ones the discount
does (CartPole: returns up to 500, but no discounted value above 100 at gamma 0.99).

:meth:`RewardScale.optimism_bound` is a tighter reward bound that tells non-terminal
rewards (paid on every step) from terminal ones (paid once): no discounted return exceeds
``max(0, r_nt) / (1 - gamma) + max(0, r_T)``. An offset of ``(1 - gamma)`` times that bound
is the smallest under which a network that starts at 0 is optimistic everywhere, with the
terminal-consistent offset (CartPole: 1.01; MiniGrid's goal of 0.97: 0.0097, where
``max |r|`` says 0.97).

:attr:`RewardScale.median_nonterminal_reward` is the typical per-step reward rather than
the largest: the median of the first ``sample_size`` non-terminal rewards. A maximum is set
by the rarest step (LunarLander: a leg touching down pays about 100 once, while the
median step of an untrained agent pays below 0); the median is the per-step reward at
least half the steps pay.
"""

from __future__ import annotations

import math
from typing import Any

import torch

__all__ = ["MEDIAN_SAMPLE", "SCALE_BASES", "START_BASES", "RewardScale"]

#: what a value scale is measured from (see :meth:`RewardScale.value_scale`)
SCALE_BASES = ("reward", "return")

#: what DualCOIN's scaled start offset is sized by: ``None`` (the scale basis), the largest
#: non-terminal reward, :meth:`RewardScale.optimism_bound`, or the median non-terminal reward
START_BASES = (None, "nonterminal", "bound", "median")

#: how many non-terminal rewards (the first ones seen) DualCOIN's median start reads
MEDIAN_SAMPLE = 10_000


class RewardScale:
    """Largest absolute reward and episode return observed so far.

    Examples:
        >>> import torch
        >>> scale = RewardScale()
        >>> scale.value_scale(0.99)  # nothing observed yet
        0.0
        >>> scale.observe(rewards=torch.tensor([0.0, 1.0, 0.0]), returns=torch.tensor([0.6]))
        >>> scale.max_abs_reward, round(scale.max_abs_return, 6)
        (1.0, 0.6)
        >>> round(scale.value_scale(0.99), 6)  # max |r| / (1 - 0.99)
        100.0
        >>> round(scale.value_scale(0.99, "return"), 6)  # min(0.6, 1 / (1 - 0.99))
        0.6
        >>> scale.observe(rewards=torch.ones(3), returns=torch.tensor([500.0]))
        >>> round(scale.value_scale(0.99, "return"), 6)  # min(500, 100)
        100.0
    """

    def __init__(self, sample_size: int = 0) -> None:
        if isinstance(sample_size, bool) or not isinstance(sample_size, int) or sample_size < 0:
            raise ValueError(f"RewardScale: sample_size must be an int >= 0, got {sample_size!r}.")
        self.max_abs_reward = 0.0
        self.max_abs_return = 0.0
        self.max_nonterminal_reward = 0.0  # the largest reward of a non-terminal step, if > 0
        self.max_terminal_reward = 0.0  # the largest reward of a terminal step, if > 0
        self.sample_size = sample_size
        # the first ``sample_size`` non-terminal rewards, in the order seen (for the median)
        self.nonterminal_sample: list[float] = []
        # the offset a scaled start set (DualCOIN writes it; ``"start"`` bonuses read it)
        self.start_offset_value = 0.0

    def observe(
        self,
        rewards: torch.Tensor | None = None,
        returns: torch.Tensor | None = None,
        terminated: torch.Tensor | None = None,
    ) -> None:
        """Takes raw rewards, finished-episode returns and (optionally) the rewards'
        terminal flags; non-finite values are ignored."""
        for name, values in (("max_abs_reward", rewards), ("max_abs_return", returns)):
            if values is None or values.numel() == 0:
                continue
            v = values.detach().abs()
            v = v[torch.isfinite(v)]
            if v.numel():
                setattr(self, name, max(getattr(self, name), float(v.max())))
        if rewards is not None and terminated is not None and rewards.numel():
            r = rewards.detach().reshape(-1)
            term = terminated.reshape(-1).bool()
            finite = torch.isfinite(r)
            for name, keep in (
                ("max_nonterminal_reward", ~term & finite),
                ("max_terminal_reward", term & finite),
            ):
                if bool(keep.any()):
                    setattr(self, name, max(getattr(self, name), float(r[keep].max())))
            room = self.sample_size - len(self.nonterminal_sample)
            if room > 0:
                kept = r[~term & finite][:room]
                self.nonterminal_sample.extend(kept.tolist())

    @property
    def median_nonterminal_reward(self) -> float | None:
        """The median of the non-terminal rewards kept (the first ``sample_size`` seen;
        the lower of the two middle values for an even count); ``None`` while none is kept.

        Examples:
            >>> import torch
            >>> scale = RewardScale(sample_size=4)
            >>> scale.observe(rewards=torch.tensor([-1.0, 3.0, 97.0, -2.0, 0.5, 5.0]),
            ...               terminated=torch.tensor([False, False, False, False, True, False]))
            >>> scale.nonterminal_sample  # the terminal 0.5 is not a per-step reward
            [-1.0, 3.0, 97.0, -2.0]
            >>> scale.median_nonterminal_reward, scale.max_nonterminal_reward
            (-1.0, 97.0)
        """
        if not self.nonterminal_sample:
            return None
        return float(torch.tensor(self.nonterminal_sample, dtype=torch.float64).median())

    @property
    def reward_scale(self) -> float:
        """``max |r|`` observed (0 before any non-zero reward)."""
        return self.max_abs_reward

    def value_scale(self, gamma: float, basis: str = "reward") -> float:
        """The size of a discounted value, from the rewards or also from the returns.

        ``basis="reward"``: ``max |r| / (1 - gamma)``, the bound ``V_max`` of optimistic
        initialisation (R-max), known from the first non-zero reward. ``basis="return"``:
        the tighter ``min(max |G|, max |r| / (1 - gamma))``, which is the scale of what
        the agent has *achieved*: tight on sparse tasks, but a stuck agent's returns
        understate what is possible (CartPole: 11 against 100).
        """
        if basis not in SCALE_BASES:
            raise ValueError(f"RewardScale: basis must be one of {SCALE_BASES}, got {basis!r}.")
        if self.max_abs_reward == 0.0:
            return 0.0
        bound = self.max_abs_reward / (1.0 - gamma)
        if basis == "reward" or self.max_abs_return == 0.0:
            return bound
        return min(self.max_abs_return, bound)

    def optimism_bound(self, gamma: float) -> float:
        """The bound ``max(0, r_nt) / (1 - gamma) + max(0, r_T)`` on a discounted return,
        from the largest non-terminal reward ``r_nt`` (paid on every step at most) and the
        largest terminal reward ``r_T`` (paid once), both observed so far (needs
        ``terminated`` in :meth:`observe`).

        With the terminal-consistent offset every value falls by ``B / (1 - gamma)``, so
        ``B = (1 - gamma) * optimism_bound`` is the smallest offset that puts every true
        value at or below 0, the start of a network: optimism on the task's own scale.

        Examples:
            >>> import torch
            >>> scale = RewardScale()  # a sparse goal worth 0.9, paid on termination
            >>> scale.observe(rewards=torch.tensor([0.0, 0.0, 0.9]),
            ...               terminated=torch.tensor([False, False, True]))
            >>> round(scale.optimism_bound(0.99), 6)  # max |r| / (1 - gamma) would say 90
            0.9
            >>> scale.observe(rewards=torch.tensor([1.0, 1.0]),  # dense: +1 per step
            ...               terminated=torch.tensor([False, True]))
            >>> round(scale.optimism_bound(0.99), 6)  # 1 / 0.01 + 1
            101.0
        """
        return self.max_nonterminal_reward / (1.0 - gamma) + self.max_terminal_reward

    def start_offset(
        self,
        gamma: float,
        fraction: float,
        start_basis: str | None = None,
        basis: str = "reward",
    ) -> tuple[bool, float | None]:
        """A start offset ``B0`` on the task's scale: ``(ready, B0)``; ``ready`` is false
        while nothing gives the scale yet, ``B0`` is ``None`` where the offset is to stay.

        - ``start_basis=None``: ``B0 / (1 - gamma)`` is ``fraction`` value scales
          (:meth:`value_scale` on ``basis``); waits for a non-zero reward.
        - ``"nonterminal"``: ``B0 = fraction * r_nt``, the largest non-terminal reward;
          with 1, the smallest offset that makes every non-terminal shifted reward at most
          0 (terminal ones get their optimism from the terminal value). Ready at once;
          where no non-terminal step paid more than 0 (sparse goals, step penalties) the
          offset stays.
        - ``"bound"``: ``B0 = fraction * (1 - gamma) * optimism_bound``; waits for a
          non-zero reward; ``0`` where no reward is positive (step penalties: a network
          starting at 0 is optimistic already).
        - ``"median"``: ``B0 = fraction * m``, ``m`` the median non-terminal reward
          (:attr:`median_nonterminal_reward`): with 1, every shifted reward of a typical
          step is at most 0. Ready at once; where the median step pays 0 or less
          (sparse goals, step penalties, an untrained lander) the offset stays.

        Examples:
            >>> import torch
            >>> scale = RewardScale()
            >>> scale.start_offset(0.99, 1.0, "bound")  # nothing seen yet
            (False, None)
            >>> scale.observe(rewards=torch.tensor([0.0, 0.5]),
            ...               terminated=torch.tensor([False, True]))
            >>> ready, b0 = scale.start_offset(0.99, 1.0, "bound")
            >>> ready, round(b0, 6)  # (1 - gamma) * 0.5
            (True, 0.005)
            >>> ready, b0 = scale.start_offset(0.99, 1.0)  # reward basis: max |r|
            >>> ready, round(b0, 6)
            (True, 0.5)
            >>> scale.start_offset(0.99, 1.0, "nonterminal")  # no non-terminal reward
            (True, None)
            >>> scale.start_offset(0.99, 1.0, "median")  # keeps no sample: sample_size=0
            (True, None)
        """
        if start_basis not in START_BASES:
            raise ValueError(
                f"RewardScale: start_basis must be one of {START_BASES}, got {start_basis!r}."
            )
        if start_basis == "nonterminal":
            r = self.max_nonterminal_reward
            return True, (fraction * r if r > 0 else None)
        if start_basis == "median":
            m = self.median_nonterminal_reward
            return True, (fraction * m if m is not None and m > 0 else None)
        if self.max_abs_reward == 0.0:
            return False, None
        if start_basis == "bound":
            return True, fraction * (1.0 - gamma) * self.optimism_bound(gamma)
        return True, fraction * (1.0 - gamma) * self.value_scale(gamma, basis)

    def state_dict(self) -> dict[str, Any]:
        return {
            "max_abs_reward": self.max_abs_reward,
            "max_abs_return": self.max_abs_return,
            "max_nonterminal_reward": self.max_nonterminal_reward,
            "max_terminal_reward": self.max_terminal_reward,
            "start_offset_value": self.start_offset_value,
            "nonterminal_sample": list(self.nonterminal_sample),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`; a negative or non-finite entry raises before any
        state changes (entries from before one existed load as empty)."""
        values = {}
        for name in (
            "max_abs_reward",
            "max_abs_return",
            "max_nonterminal_reward",
            "max_terminal_reward",
            "start_offset_value",
        ):
            v = float(state_dict.get(name, 0.0))
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"RewardScale.load_state_dict: {name} must be >= 0, got {v!r}.")
            values[name] = v
        sample = [float(x) for x in state_dict.get("nonterminal_sample", [])]
        if not all(math.isfinite(x) for x in sample):
            raise ValueError("RewardScale.load_state_dict: nonterminal_sample must be finite.")
        for name, v in values.items():
            setattr(self, name, v)
        self.nonterminal_sample = sample[: self.sample_size] if self.sample_size else sample

    def __repr__(self) -> str:
        return (
            f"RewardScale(max_abs_reward={self.max_abs_reward:.4g}, "
            f"max_abs_return={self.max_abs_return:.4g})"
        )
