"""The per-step reward cap ``c`` of ``RewardOffset(terminal="capped")``.

``V_T = -min(B, c) / (1 - gamma)`` charges the absorbing state the offset only up to what
a step of the task pays. Which step: ``cap="largest"`` takes the largest non-terminal
reward seen, ``cap="median"`` the median of the first :data:`CAP_SAMPLE` non-terminal
rewards the transform shifts (at least 0 either way). A maximum is set by the rarest step:
LunarLander-v3 pays about +100 on the step a leg touches down, while its typical step pays
below 0; with the largest the capped value is the closed form there, with the median the
plain offset, as on every task whose typical step pays nothing.

``ending_floor=True`` raises the charge to at least ``m``, the largest terminal reward seen
(at least 0), and never above the closed form's ``B / (1 - gamma)``:
``V_T = -min(B / (1 - gamma), max(min(B, c) / (1 - gamma), m))``. A found ending is then
worth at most about ``(1 - gamma) m - B``, the level where an unvisited state's values
start, instead of ``r_T - B`` above it, so that a greedy agent does not stop at the first
goal it reaches (the paper's bridge: +10 found before +30) while the per-step cost stays
the plain offset's on tasks whose steps pay nothing.

``iteration_charge=True`` charges every raise of the offset past its start ``B_s`` (the
offset when COIN iterations may begin, :meth:`StepRewardCap.mark_charge_base`) as the
closed form does: ``V_T = -min(B / (1 - gamma), charge(B) + (B - B_s) / (1 - gamma))``.
A COIN iteration adding ``b`` then lowers every value by ``b / (1 - gamma)`` (Lemma 2),
as the closed form's iterations do, instead of by ``b`` per step left to the ending (a
few ``b`` on short episodes, too little to send a greedy agent past what it has found),
while the start keeps the capped value's charge.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, cast

import torch

from torchrl_coin.transforms._median_sample import (
    CAP_SAMPLE,
    HOST_WRITE_MAX,
    FillState,
    HostMedian,
    sample_extend,
    sample_median,
)
from torchrl_coin.transforms._shift import discount_k, terminal_flags

__all__ = ["CAP_SAMPLE", "CAP_STATISTICS", "StepRewardCap", "sample_extend", "sample_median"]

#: what the cap is read from: the largest non-terminal reward, or the median one
CAP_STATISTICS = ("largest", "median")


class StepRewardCap:
    """The ``step_reward_cap`` buffer of a :class:`~torchrl_coin.RewardOffset` and how it
    follows the shifted rewards. A mixin: it registers its buffers on the transform."""

    # set by the transform this mixes into (its buffers and its discount)
    if TYPE_CHECKING:
        gamma: float | None
        terminal: str
        terminated_key: Any
        offset: torch.Tensor
        step_reward_cap: torch.Tensor
        ending_reward_max: torch.Tensor
        charge_base: torch.Tensor
        cap_sample: torch.Tensor
        cap_sample_count: torch.Tensor
        _buffers: dict[str, torch.Tensor]

        def register_buffer(
            self, name: str, tensor: torch.Tensor | None, persistent: bool = True
        ) -> None: ...

    def _init_cap(
        self, cap: str, ending_floor: bool = False, iteration_charge: bool = False
    ) -> None:
        """Registers the buffers of ``cap`` (one of :data:`CAP_STATISTICS`), of
        ``ending_floor`` and of ``iteration_charge`` (all checked by
        :class:`~torchrl_coin.RewardOffset` with its other arguments)."""
        self.cap = cap
        self.ending_floor = ending_floor
        self.iteration_charge = iteration_charge
        if iteration_charge:  # the start offset B_s (nan: not marked yet, no extra charge)
            self.register_buffer("charge_base", torch.tensor(float("nan"), dtype=torch.float32))
        self._charge_marked = False  # host-side: B_s is known to be set (no device read)
        if ending_floor:  # the largest terminal reward seen, at least 0
            self.register_buffer("ending_reward_max", torch.tensor(0.0, dtype=torch.float32))
        # the cap c (terminal="capped"), at least 0
        self.register_buffer("step_reward_cap", torch.tensor(0.0, dtype=torch.float32))
        if cap == "median":  # the first CAP_SAMPLE non-terminal rewards and how many are kept
            self.register_buffer("cap_sample", torch.zeros(CAP_SAMPLE, dtype=torch.float32))
            self.register_buffer("cap_sample_count", torch.tensor(0, dtype=torch.long))
        self._reset_fill_state()

    def _reset_fill_state(self) -> None:
        """Host-side bookkeeping of the median sample (no device read per write): the
        rewards written so far bound how many it holds, so whether it is full is read
        only once that bound reaches :data:`CAP_SAMPLE`, then every tenth of it more, until
        it is (a handful of reads per run); a full sample's median no longer changes."""
        self._fill = FillState()

    @property
    def _cap_full(self) -> bool:
        """Whether the median sample is known to be full (host-side)."""
        return self._fill.full

    def _observe_tensors(
        self,
        reward: torch.Tensor,
        terminated: torch.Tensor | None,
        steps: torch.Tensor | None = None,
    ) -> None:
        """:meth:`observe_rewards` with tensor ops on the data's device (any batch)."""
        if reward.numel() == 0:
            return
        with torch.no_grad():
            terminated = terminal_flags(reward, terminated, self.terminal, self.terminated_key)
            finite = torch.isfinite(reward)
            gk = None if steps is None else discount_k(reward, steps, self.gamma)
            self._observe_step_rewards(reward, terminated, gk, finite)
            self._observe_ending_rewards(reward, terminated, finite)

    def _observe_step_rewards(
        self,
        reward: torch.Tensor,
        terminated: torch.Tensor,
        gk: torch.Tensor | None,
        finite: torch.Tensor | None = None,
    ) -> None:
        """Updates :attr:`step_reward_cap` from written finite non-terminal rewards (an
        n-step reward counts as its mean discounted per-step reward,
        ``r (1 - gamma) / (1 - gamma^k)``): raised to the largest, or, with
        ``cap="median"``, set to the median of the sample while it fills. No host read (but
        for the handful that tell when the sample has filled); called without gradients
        (:meth:`observe_rewards`). ``finite`` may give ``isfinite(reward)`` where the caller has it (1-step rewards)."""
        per_step = reward.detach().reshape(-1)
        if gk is not None:
            scale = 1.0 - cast(float, self.gamma)
            per_step = per_step * scale / (1.0 - gk.reshape(-1)).clamp_min(1e-12)
            finite = None
        if finite is None:
            finite = torch.isfinite(per_step)
        # finite and not terminal (True > False is the only true comparison of two flags)
        keep = torch.gt(finite.reshape(-1), terminated.reshape(-1))
        cap = self.step_reward_cap
        if self.cap == "largest":
            top = per_step.masked_fill(~keep, -torch.inf).max().to(cap.device, cap.dtype)
            cap.copy_(torch.maximum(cap, top))
            return
        fill = self._fill
        if fill.full:
            return
        buffers = self._buffers
        sample, count = buffers["cap_sample"], buffers["cap_sample_count"]
        per_step, keep = per_step.to(sample.device), keep.to(sample.device)
        n = per_step.numel()
        if fill.bound + n <= CAP_SAMPLE:
            median = self._cap_write(sample, count, per_step.to(sample.dtype), keep)
        else:  # it may fill in this write: entries past its end are dropped
            sample_extend(sample, count, per_step, keep)
            median = sample_median(sample, count)
            fill.padded = None
        median = median.to(cap.dtype)
        # an empty sample keeps the cap (0)
        torch.where(torch.isnan(median), cap, median.clamp_min(0.0), out=cap)
        fill.wrote(int(n), lambda: int(count))  # the handful of host reads per run

    def _observe_on_host(self, reward: torch.Tensor, terminated: torch.Tensor | None) -> bool:
        """:meth:`_observe_step_rewards` and :meth:`_observe_ending_rewards` of a CPU write
        of up to :data:`HOST_WRITE_MAX` 1-step rewards (what a replay buffer of a few frames
        per batch writes), read on the host, where that waits for nothing: the same sample,
        count, cap and largest ending reward, without a ``nanmedian`` over the sample per
        write, and the cap and the largest ending reward written only where their values
        change (so that the sample-time shift's constants stay made). Returns ``False``
        (nothing done) where it does not apply: another device, more rewards, terminal
        flags of another size, ``cap="largest"``. Runs without autograd's context:
        nothing it does is recorded.

        The median is :func:`sample_median`'s, bit for bit; among equal middle
        values the heaps do not say which zero (``0.0`` or ``-0.0``) ``nanmedian`` returns,
        so a sample holding zeros of both signs takes :func:`sample_median` where the
        median is zero."""
        if self.cap != "median" or terminated is None or not (reward.is_cpu and terminated.is_cpu):
            return False
        n = reward.numel()
        if n > HOST_WRITE_MAX or terminated.numel() != n or n == 0:
            return False
        fill = self._fill
        best = self._buffers["ending_reward_max"] if self.ending_floor else None
        if best is not None and not best.is_cpu:
            return False
        host = None
        if not fill.full:  # a full sample and its cap no longer change: only the floor can
            host = fill.host
            if host is None or not host.current(self._buffers):
                buffers = self._buffers
                sample, count, cap = (
                    buffers["cap_sample"],
                    buffers["cap_sample_count"],
                    buffers["step_reward_cap"],
                )
                if not (sample.is_cpu and count.is_cpu and cap.is_cpu):
                    return False
                host = fill.host = HostMedian(sample, count, cap)
        dtype = self._buffers["cap_sample"].dtype
        if n == 1:  # one frame per batch: the common case, without lists
            ended = bool(terminated.item())
            if host is None and not ended:
                return True  # nothing this write could change
            raw = reward.item()
            finite = math.isfinite(raw)  # of the reward as written, as isfinite(reward)
            value = raw if reward.dtype == dtype else float(reward.to(dtype).item())
            if host is not None:
                if finite and not ended and host.held < host.size:
                    host.write(value)
                    fill.padded = None  # its copy with NaN padding is made again when read
                fill.wrote_on_host(1, host.held)
            if best is not None and ended and finite and value > float(best):
                # torch.maximum keeps the first of equal values (and NaN)
                best.fill_(value)
            return True
        flags = [bool(e) for e in terminated.reshape(-1).tolist()]
        if host is None and not any(flags):
            return True
        raws = reward.reshape(-1).tolist()
        values = raws if reward.dtype == dtype else reward.reshape(-1).to(dtype).tolist()
        written = [(v, e) for v, e, r in zip(values, flags, raws) if math.isfinite(r)]
        if host is not None:
            host.write_many([v for v, e in written if not e])
            fill.padded = None
            fill.wrote_on_host(n, host.held)
        if best is not None:
            top = max((v for v, e in written if e), default=None)
            if top is not None and top > float(best):  # torch.maximum keeps the first of equals
                best.fill_(top)
        return True

    def _cap_write(
        self, sample: torch.Tensor, count: torch.Tensor, values: torch.Tensor, keep: torch.Tensor
    ) -> torch.Tensor:
        """:func:`sample_extend` where the sample has room for every value written (the
        host-side bound says so), and the new median (:func:`sample_median`'s): the values
        kept go, in order, to the slots from ``count`` on, the others to the slots after
        those, which keep what they hold; the NaN-padded copy takes the same writes."""
        fill = self._fill
        padded = self._padded_sample(sample, count)
        n = values.numel()
        if n == 1:  # the next slot, kept or not
            index = fill.count_view
        else:
            kept_before = torch.cumsum(keep, 0)
            skipped_before = torch.arange(1, n + 1, device=values.device) - kept_before
            added = kept_before[-1]
            index = torch.where(keep, kept_before - 1, skipped_before - 1 + added) + count
        sample.scatter_(0, index, torch.where(keep, values, sample.gather(0, index)))
        padded.scatter_(0, index, torch.where(keep, values, torch.nan))
        if n == 1:
            fill.count_view.add_(keep)
        else:
            count.add_(added)
        fill.padded_of = (sample, count, sample._version, count._version)
        return padded.nanmedian()

    def _padded_sample(self, sample: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
        """The median sample with NaN past ``count`` (what :func:`sample_median` reads),
        made again where the buffers changed other than by :meth:`_cap_write` (a load, a
        move to another device)."""
        fill = self._fill
        of = fill.padded_of
        padded = fill.padded
        if (
            padded is None
            or of[0] is not sample
            or of[1] is not count
            or of[2] != sample._version
            or of[3] != count._version
        ):
            filled = torch.arange(sample.numel(), device=sample.device) < count
            padded = torch.where(filled, sample.reshape(-1), torch.nan)
            fill.padded = padded
            fill.count_view = count.view(1)
        return padded

    def median_step_reward(self) -> float | None:
        """``cap="median"``: the median of the non-terminal rewards written so far (the
        first :data:`CAP_SAMPLE`; ``None`` while none is, or with another cap). One host
        read. :class:`~torchrl_coin.DualCOIN`'s median start reads it, so that a run keeps
        one median of its per-step rewards."""
        if self.cap != "median":
            return None
        m = float(sample_median(self.cap_sample, self.cap_sample_count))
        return None if math.isnan(m) else m

    def capped_charge(self, offset: torch.Tensor) -> torch.Tensor:
        """What the capped value charges for the absorbing state, ``-V_T`` (0-d tensor):
        ``min(B, c) / (1 - gamma)``, with ``ending_floor`` raised to the largest terminal
        reward ``m`` and kept at most ``B / (1 - gamma)``."""
        scale = 1.0 - cast(float, self.gamma)
        charge = torch.minimum(offset, self.step_reward_cap) / scale
        if self.ending_floor:
            floor = self.ending_reward_max.to(charge.dtype)
            charge = torch.minimum(offset / scale, torch.maximum(charge, floor))
        if self.iteration_charge:
            base = self.charge_base.to(charge.dtype)
            raised = torch.where(torch.isnan(base), torch.zeros_like(offset), offset - base)
            charge = torch.minimum(offset / scale, charge + raised.clamp_min(0.0) / scale)
        return charge

    @torch.no_grad()
    def mark_charge_base(self) -> None:
        """``iteration_charge``: takes the current offset as the start ``B_s`` whose later
        raises are charged as the closed form charges them (once; later calls keep it).
        :class:`~torchrl_coin.DualCOIN` calls it when its iterations may begin."""
        if not self.iteration_charge or self._charge_marked:
            return
        if bool(torch.isnan(self.charge_base)):
            self.charge_base.copy_(self.offset)
        self._charge_marked = True

    def _observe_ending_rewards(
        self, reward: torch.Tensor, terminated: torch.Tensor, finite: torch.Tensor | None = None
    ) -> None:
        """Raises :attr:`ending_reward_max` to the largest finite terminal reward written
        (an n-step reward counts as it is, the discounted sum up to the ending).
        ``finite`` may give ``isfinite(reward)`` where the caller has it."""
        if not self.ending_floor:
            return
        if finite is None:
            finite = torch.isfinite(reward)
        keep = terminated & finite
        # no host read: a write without an ending leaves it as it is
        top = torch.where(keep, reward.detach(), -torch.inf).max()
        best = self.ending_reward_max
        torch.maximum(best, top.to(best.device, best.dtype), out=best)

    def _fill_missing_cap_state(self, state_dict: dict[str, Any], prefix: str) -> None:
        """A state dict written before the cap existed: it starts where a fresh transform
        starts (0, no sample), as the run that wrote it had it."""
        names = ["step_reward_cap"] + (
            ["cap_sample", "cap_sample_count"] if self.cap == "median" else []
        )
        names += ["ending_reward_max"] if self.ending_floor else []
        for name in names:
            state_dict.setdefault(prefix + name, torch.zeros_like(getattr(self, name)))
        self._charge_marked = False  # read the loaded B_s again at the next mark
        self._reset_fill_state()  # whether the loaded sample is full is read at the next write
        self._fill.next_check = 0
        self._fill.bound = CAP_SAMPLE  # how many it holds too: not known before that read
        if self.iteration_charge:  # no start marked: no extra charge
            state_dict.setdefault(
                prefix + "charge_base", torch.full_like(self.charge_base, math.nan)
            )
