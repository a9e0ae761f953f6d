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
from collections.abc import Callable
from typing import Any

import torch

from torchrl_coin.transforms._step_cap import sample_extend, sample_median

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

    The maxima are kept as 0-d tensors on the observed data's device and updated with
    masked ops, so :meth:`observe` makes no host read; they are read (as floats) where a
    rule asks for them.

    Args:
        sample_size (int, optional): how many non-terminal rewards (the first ones seen)
            to keep for :attr:`median_nonterminal_reward`. Defaults to ``0`` (none).

    Keyword Args:
        median (callable, optional): where the median comes from instead of a sample of
            its own: a callable returning it (or ``None``). :class:`~torchrl_coin.DualCOIN`
            passes the :meth:`~torchrl_coin.RewardOffset.median_step_reward` of a
            ``RewardOffset(cap="median")``, which keeps that median from the rewards
            written to the replay buffer, so a run has one median. Defaults to ``None``.

    Its :attr:`before_use` (a callable, or ``None``) is called before each read and each
    :meth:`observe`: :class:`~torchrl_coin.DualCOIN`'s signal tracker, which defers the
    observations of collected batches, hands them over there, so that every reader sees
    every batch observed so far, in order.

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

    #: the maxima kept (0-d tensors; each read as a float attribute of the same name)
    MAXIMA = ("max_abs_reward", "max_abs_return", "max_nonterminal_reward", "max_terminal_reward")

    def __init__(
        self, sample_size: int = 0, *, median: Callable[[], float | None] | None = None
    ) -> None:
        if isinstance(sample_size, bool) or not isinstance(sample_size, int) or sample_size < 0:
            raise ValueError(f"RewardScale: sample_size must be an int >= 0, got {sample_size!r}.")
        if median is not None and (sample_size or not callable(median)):
            raise ValueError(
                "RewardScale: median= is a callable that replaces the sample; pass it with "
                f"sample_size=0, got median={median!r}, sample_size={sample_size}."
            )
        # max |r|, max |G|, the largest non-terminal and terminal rewards (at least 0)
        self._maxima = torch.zeros(len(self.MAXIMA), dtype=torch.float32)
        self.sample_size = sample_size
        self._median = median
        # the first ``sample_size`` non-terminal rewards, in the order seen (for the median)
        self._sample = torch.zeros(sample_size, dtype=torch.float32)
        self._sample_count = torch.zeros((), dtype=torch.long)
        # the offset a scaled start set (DualCOIN writes it; ``"start"`` bonuses read it)
        self.start_offset_value = 0.0
        #: called before each read and each observe: hands over deferred observations
        self.before_use: Callable[[], None] | None = None

    def __getattr__(self, name: str) -> float:
        if name in RewardScale.MAXIMA and "_maxima" in self.__dict__:
            self._use()
            return float(self.__dict__["_maxima"][RewardScale.MAXIMA.index(name)])
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _use(self) -> None:
        hook = self.__dict__.get("before_use")
        if hook is not None:
            hook()

    @torch.no_grad()
    def observe(
        self,
        rewards: torch.Tensor | None = None,
        returns: torch.Tensor | None = None,
        terminated: torch.Tensor | None = None,
    ) -> None:
        """Takes raw rewards, finished-episode returns and (optionally) the rewards'
        terminal flags; non-finite values are ignored. No host read."""
        self._use()
        tops: list[torch.Tensor | None] = []
        for values, keep in self._observed(rewards, returns, terminated):
            if values is None:
                tops.append(None)
                continue
            if values.device != self._maxima.device:
                self._maxima = self._maxima.to(values.device)
                self._sample = self._sample.to(values.device)
                self._sample_count = self._sample_count.to(values.device)
            keep = keep & torch.isfinite(values)
            tops.append(values.masked_fill(~keep, 0.0).max().to(self._maxima.dtype))
        if any(t is not None for t in tops):
            new = torch.stack([t if t is not None else self._maxima[i] for i, t in enumerate(tops)])
            self._maxima = torch.maximum(self._maxima, new)
        if self.sample_size and rewards is not None and terminated is not None and rewards.numel():
            r = rewards.detach().reshape(-1)
            keep = ~terminated.reshape(-1).bool().to(r.device) & torch.isfinite(r)
            sample_extend(self._sample, self._sample_count, r, keep)

    @staticmethod
    def _observed(
        rewards: torch.Tensor | None, returns: torch.Tensor | None, terminated: torch.Tensor | None
    ) -> list[tuple[torch.Tensor | None, Any]]:
        """``(values, mask)`` for each of :attr:`MAXIMA` (``None`` where nothing says it)."""
        out: list[tuple[torch.Tensor | None, Any]] = []
        for values in (rewards, returns):
            if values is not None and values.numel() > 0:
                out.append((values.detach().abs().reshape(-1), True))
            else:
                out.append((None, None))
        if rewards is None or terminated is None or not rewards.numel():
            return [*out, (None, None), (None, None)]
        r = rewards.detach().reshape(-1)
        term = terminated.reshape(-1).bool().to(r.device)
        return [*out, (r, ~term), (r, term)]

    @property
    def nonterminal_sample(self) -> list[float]:
        """The non-terminal rewards kept for the median, in the order seen (a host read)."""
        self._use()
        return self._sample[: int(self._sample_count)].tolist()

    @property
    def median_nonterminal_reward(self) -> float | None:
        """The median of the non-terminal rewards kept (the first ``sample_size`` seen;
        the lower of the two middle values for an even count); ``None`` while none is kept.
        With ``median=...`` the value that callable returns.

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
        if self._median is not None:
            return self._median()
        self._use()
        m = float(sample_median(self._sample, self._sample_count))
        return None if math.isnan(m) else m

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
        out: dict[str, Any] = {name: getattr(self, name) for name in self.MAXIMA}
        out["start_offset_value"] = self.start_offset_value
        out["nonterminal_sample"] = self.nonterminal_sample
        return out

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`; a negative or non-finite entry raises before any
        state changes (entries from before one existed load as empty)."""
        values = {}
        for name in (*self.MAXIMA, "start_offset_value"):
            v = float(state_dict.get(name, 0.0))
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"RewardScale.load_state_dict: {name} must be >= 0, got {v!r}.")
            values[name] = v
        sample = [float(x) for x in state_dict.get("nonterminal_sample", [])]
        if not all(math.isfinite(x) for x in sample):
            raise ValueError("RewardScale.load_state_dict: nonterminal_sample must be finite.")
        device = self._maxima.device
        self._maxima = torch.tensor([values[n] for n in self.MAXIMA], device=device)
        self.start_offset_value = values["start_offset_value"]
        kept = torch.tensor(sample[: self.sample_size], dtype=torch.float32, device=device)
        self._sample = torch.zeros(self.sample_size, dtype=torch.float32, device=device)
        self._sample[: kept.numel()] = kept
        self._sample_count = torch.tensor(kept.numel(), device=device)

    def __repr__(self) -> str:
        return (
            f"RewardScale(max_abs_reward={self.max_abs_reward:.4g}, "
            f"max_abs_return={self.max_abs_return:.4g})"
        )
