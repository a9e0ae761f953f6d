"""What :class:`~torchrl_coin.DualCOIN` reads from collected batches and learner updates."""

from __future__ import annotations

import warnings
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key

from torchrl_coin.coin._batch_reads import flat_cat, is_host_frame, plain_signals
from torchrl_coin.coin._host_frames import HostFrames
from torchrl_coin.coin.keys import KEY_HINTS, COINKeys
from torchrl_coin.coin.probes import ValueProbe
from torchrl_coin.coin.scale import RewardScale
from torchrl_coin.coin.triggers import Trigger

__all__ = ["SignalTracker"]


#: a collected batch as the tracker keeps it until the next fold: copies of its rewards,
#: done flags (shaped as the returns), episode returns and terminal flags (or ``None``)
_Pending = tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]


class SignalTracker:
    """The controller's inputs: env steps, rewards, episode returns (:meth:`observe`) and
    learner updates with their TD errors (:meth:`observe_loss`).

    It counts ``frames``, ``episodes`` and ``updates`` (its :meth:`state_dict`) and hands
    what it reads to the parts that use it: the trigger, the scale tracker (where
    ``tracks_scale``), the probe's window of recent transitions (a converged trigger
    whose probe does not read it from the replay buffer) and the ``RewardOffset``'s
    absorbing terminal value.

    :meth:`observe` makes no host read of a device: it counts the frames, copies the few
    tensors it reads (rewards, done flags, returns, terminal flags; a collector may reuse a
    batch's memory for the next one) and keeps them pending; of a one-frame batch on the
    CPU it keeps the values (a read there waits for no device, and costs less than a copy).
    :meth:`fold` checks them and hands them over, all pending batches in one vectorised
    pass: before anything reads what they change (:attr:`episodes`, the scale tracker's
    statistics, the trigger's episode returns: the controller folds before it asks a
    trigger that reads them, and at :meth:`state_dict`), and once :data:`FOLD_FRAMES`
    frames are pending, which bounds the memory kept. Every reader sees the same numbers
    as if each batch had been handed over when it was observed.

    Args:
        keys (COINKeys): where the signals are read.
        trigger (Trigger): the trigger fed.
        scale (RewardScale): the scale tracker fed where ``tracks_scale``.
        probe (ValueProbe): the probe whose recent window a converged trigger measures.
        reward_offset: the offset transform (its terminal mode says what is read).
        loss_module: the loss (its ``in_keys`` are what the recent window keeps), or ``None``.
        tracks_scale (bool): whether the scale tracker is fed.
        reads_terminated (bool): whether terminal flags are read (a start on the median
            non-terminal reward reads them beside the offset's terminal modes).
        recent (int): how many recent transitions the probe keeps.
        keeps_window (bool): whether the probe's window is kept from the observed batches
            (a converged trigger whose probe reads no :class:`~torchrl_coin.coin.probes.BufferWindow`).
    """

    #: pending frames at which :meth:`observe` folds them
    FOLD_FRAMES = 256

    def __init__(
        self,
        keys: COINKeys,
        trigger: Trigger,
        scale: RewardScale,
        probe: ValueProbe,
        reward_offset: Any,
        loss_module: Any,
        *,
        tracks_scale: bool,
        reads_terminated: bool,
        recent: int,
        keeps_window: bool,
    ) -> None:
        self.keys = keys
        self._next_subkeys = keys.next_subkeys()
        self.trigger = trigger
        self.scale = scale
        self.probe = probe
        self.reward_offset = reward_offset
        self.loss_module = loss_module
        self.tracks_scale = tracks_scale
        self.reads_terminated = reads_terminated
        self.recent = recent
        self.keeps_window = keeps_window
        self.frames = 0
        self._episodes = 0
        self.updates = 0
        self._pending: list[_Pending] = []
        self._pending_frames = 0
        # one-frame CPU batches kept as host values until the next fold
        self._host = HostFrames()
        # the window's keys (the loss's in_keys) with their "next" sub-keys, or None
        self._window_keys: list[tuple[NestedKey, str | None]] | None = None
        if loss_module is not None and loss_module.in_keys:
            self._window_keys = [
                (
                    key,
                    key[1]
                    if isinstance(key, tuple) and len(key) == 2 and key[0] == "next"
                    else None,
                )
                for key in (unravel_key(k) for k in loss_module.in_keys)
            ]
        # the signals' keys, as the window's are written (a signal read there is shared)
        self._shared = {
            name: unravel_key(getattr(keys, name)) for name in ("reward", "done", "terminated")
        }
        scale.before_use = self.fold
        # the signals' names in "next" where every one is read there (the default keys)
        subs = [self._next_subkeys[n] for n in ("reward", "done", "episode_reward", "terminated")]
        self._plain_names: list[str] | None = None
        if all(isinstance(n, str) for n in subs):
            self._plain_names = [n for n in subs if n is not None]
        # whether observe_loss reads the TD errors the loss wrote into the sample
        self._needs_td = trigger.uses_td_errors or (
            trigger.uses_convergence and loss_module is None
        )

    @property
    def episodes(self) -> int:
        """Episodes that ended (folds the pending batches first)."""
        if self._pending_frames:
            self.fold()
        return self._episodes

    @property
    def pending_frames(self) -> int:
        """Frames observed and not folded yet."""
        return self._pending_frames

    def _get(
        self, batch: TensorDictBase, name: str, nxt: TensorDictBase | None = None
    ) -> torch.Tensor:
        key = getattr(self.keys, name)
        # keys under "next" are read from the "next" sub-tensordict (one nested lookup, not four)
        sub = self._next_subkeys[name]
        value = (
            nxt.get(sub, None) if (sub is not None and nxt is not None) else batch.get(key, None)
        )
        if value is None:
            raise KeyError(
                f"DualCOIN.observe: key {key!r} ({name}) not found in the collected batch "
                f"(looked in the tensordict given to observe(), keys: "
                f"{sorted(map(str, batch.keys(True, True)))}); {KEY_HINTS[name]}."
            )
        return value

    def observe(self, batch: TensorDictBase) -> None:
        """Reads a collected batch: env steps, rewards and the returns of episodes that ended.

        Returns are read at ``keys.episode_reward`` where ``keys.done`` is true, in
        storage order (so several episodes ending in one batch of a vectorised env
        all count). A missing key or a non-scalar reward raises here, before any state
        changes. The frames are counted at once; the rest is checked and handed over at
        the next :meth:`fold`, where a NaN or infinite reward raises a ``ValueError``
        that names its frames, before any state changes.
        """
        reads_terminated = self.reward_offset.terminal != "plain" or self.reads_terminated
        pending = self._pending
        # one-frame CPU batches are kept as host values, after any pending on the CPU
        on_host = not self.keeps_window and (not pending or pending[0][0].is_cpu)
        signals = plain_signals(self._plain_names, batch, reads_terminated)
        if on_host and signals is not None and is_host_frame(signals):
            self._keep_frame(*signals[1:])  # the common case, read directly
            return
        if signals is not None:
            nxt, reward, done, ep_reward, terminated = signals
        else:
            nxt = batch.get("next", None)
            reward = self._get(batch, "reward", nxt)
            done = self._get(batch, "done", nxt)
            ep_reward = self._get(batch, "episode_reward", nxt)
            terminated = self._get(batch, "terminated", nxt) if reads_terminated else None
        if ep_reward.shape[-1:] != (1,) or reward.shape[-1:] != (1,):
            raise ValueError(
                "DualCOIN.observe: rewards must be scalar per step (shape [..., 1]); got "
                f"reward {tuple(reward.shape)} and episode return {tuple(ep_reward.shape)}. "
                "Vector or multi-agent rewards have no single return to watch: reduce them "
                "to one reward per step (e.g. a sum transform) before COIN."
            )
        raw_done = done
        if done.shape != ep_reward.shape:
            done = done.expand_as(ep_reward) if done.numel() < ep_reward.numel() else done
            done = done.reshape(ep_reward.shape)
        if on_host and HostFrames.applies(reward, done, ep_reward, terminated):
            self._keep_frame(reward, done, ep_reward, terminated)
            return
        self._flush_host()
        pending = self._pending
        # is_cpu first: a device comparison builds two device objects
        if (
            pending
            and not (reward.is_cpu and pending[0][0].is_cpu)
            and reward.device != pending[0][0].device
        ):
            self.fold()  # the pending batches are concatenated: one device at a time
        copies = (
            reward.clone(),
            done.clone(),
            ep_reward.clone(),
            None if terminated is None else terminated.clone(),
        )
        num_frames = int(batch.numel())
        self._pending.append(copies)
        if self.keeps_window:
            shared = {self._shared["reward"]: copies[0]}
            if done is raw_done:
                shared[self._shared["done"]] = copies[1]
            if copies[3] is not None:
                shared[self._shared["terminated"]] = copies[3]
            self._keep_recent(batch, nxt, num_frames, shared)
        self._count(num_frames)

    def _keep_frame(
        self,
        reward: torch.Tensor,
        done: torch.Tensor,
        ep_reward: torch.Tensor,
        terminated: torch.Tensor | None,
    ) -> None:
        """Keeps one CPU frame's signals as host values and counts it."""
        before = self._host.keep(reward, done, ep_reward, terminated)
        if before is not None:  # frames of other dtypes: one batch of their own
            self._pending.append(before)
        self._count(1)

    def _count(self, num_frames: int) -> None:
        """Counts the frames of an observed batch, and folds once enough are pending."""
        self._pending_frames += num_frames
        self.frames += num_frames
        self.trigger.observe_steps(num_frames)
        if self._pending_frames >= self.FOLD_FRAMES:
            self.fold()

    def _flush_host(self) -> None:
        """The one-frame batches kept on the host, as one pending batch after those before."""
        kept = self._host.take()
        if kept is not None:
            self._pending.append(kept)

    def fold(self) -> None:
        """Checks the pending batches and hands them over (episode count, the trigger's
        episode returns, the scale tracker), all of them in one pass; at most two host
        reads. A NaN or infinite reward raises a ``ValueError`` naming its frames before
        any state changes (the batches stay pending: every later fold raises again,
        until :meth:`load_state_dict` restores a state)."""
        self._flush_host()
        pending = self._pending
        if not pending:
            return
        reward, done, ep_reward = (flat_cat([p[i] for p in pending]) for i in range(3))
        terms = [p[3] for p in pending]
        terminated = None if any(t is None for t in terms) else flat_cat(terms)
        # one host read: are the rewards finite, did an episode end, is a return non-finite
        flags = torch.stack(
            [
                torch.isfinite(reward).all(),
                done.any(),
                (done & ~torch.isfinite(ep_reward)).any(),
            ]
        ).tolist()
        rewards_finite, any_done, bad_return = flags
        if not rewards_finite:
            raise ValueError(self._bad_rewards(reward))
        if any_done and bad_return:
            warnings.warn("DualCOIN.observe: skipped non-finite episode returns.", stacklevel=3)
            done = done & torch.isfinite(ep_reward)
        self._pending = []
        self._pending_frames = 0
        returns = None
        if any_done:
            returns = ep_reward[done]  # the second host read, only when an episode ended
            self._episodes += int(returns.numel())
            self.trigger.observe_episodes(returns)
        if self.tracks_scale:
            self.scale.observe(rewards=reward, returns=returns, terminated=terminated)

    def _bad_rewards(self, reward: torch.Tensor) -> str:
        """The error of a fold that found non-finite rewards: which frames, what to fix."""
        first = self.frames - self._pending_frames
        bad = (~torch.isfinite(reward)).nonzero().reshape(-1)
        frames = (bad + first).tolist()
        shown = ", ".join(map(str, frames[:10])) + (", ..." if len(frames) > 10 else "")
        return (
            f"DualCOIN.observe: non-finite reward {reward[bad[0]].item()} at frame {frames[0]} "
            f"(non-finite rewards at frames {shown}; found where the frames {first} to "
            f"{self.frames - 1}, observed since the last fold, were checked). Fix the env or "
            "filter the batches before observe() and the replay buffer. Nothing was "
            "changed: these batches stay pending, and every fold raises again until a "
            "state is loaded with load_state_dict()."
        )

    def _keep_recent(
        self,
        batch: TensorDictBase,
        nxt: TensorDictBase | None,
        num_frames: int,
        shared: dict[NestedKey, torch.Tensor],
    ) -> None:
        """Keeps the batch's copy of the loss's inputs in the probe's window (the copies of
        the signals made for the fold are shared)."""
        plan = self._window_keys
        if plan is None:
            keys = self.loss_module.in_keys if self.loss_module is not None else None
            self.probe.keep_recent(batch, self.recent, keys)
            return
        ndim = batch.batch_dims
        found: list[NestedKey] = []
        tensors: list[torch.Tensor] = []
        for key, sub in plan:
            value = shared.get(key)
            if value is None:
                got = (
                    nxt.get(sub, None)
                    if sub is not None and nxt is not None
                    else batch.get(key, None)
                )
                if got is None:
                    continue  # as select(strict=False): a key the batch lacks is left out
                if not isinstance(got, torch.Tensor):  # a nested tensordict or non-tensor
                    self.probe.keep_recent(batch, self.recent, self.loss_module.in_keys)
                    return
                value = got.clone()
            if ndim != 1:
                value = value.reshape(num_frames, *value.shape[ndim:])
            found.append(key)
            tensors.append(value)
        self.probe.keep_recent_leaves(
            tuple(found), tuple(tensors), num_frames, batch.device, self.recent
        )

    def observe_loss(self, sample: TensorDictBase | None = None) -> None:
        """Counts one learner update; call it after each update, with the sampled batch.

        It advances the absorbing terminal value of a ``RewardOffset(terminal="absorbing")``
        by one update (with ``absorbing_clock="terminals"``, by one per terminal
        transition in ``sample``; with ``"batches"``, by one if ``sample`` holds any),
        and hands the TD errors that the loss wrote into ``sample`` (``DQNLoss`` writes
        the squared TD error at ``"td_error"``) to a trigger that reads them.
        """
        self.updates += 1
        if self.reward_offset.terminal == "absorbing":
            self._advance_absorbing(sample)
        if not self._needs_td or sample is None:
            return
        td = sample.get(self.keys.td_error, None)
        if td is None:
            raise KeyError(
                f"DualCOIN.observe_loss: key {self.keys.td_error!r} not found in the sampled "
                "batch; call observe_loss after the loss (DQNLoss writes it), or pass keys=COINKeys(td_error=...)"
            )
        abs_td = td.detach().clamp_min(0).sqrt()
        if self.trigger.uses_td_errors:
            self.trigger.observe_td_errors(abs_td)
        if self.trigger.uses_convergence and self.loss_module is None:
            self.probe.observe_td(abs_td)

    def _advance_absorbing(self, sample: TensorDictBase | None) -> None:
        offset = self.reward_offset
        if offset.terminal != "absorbing":
            return
        if offset.absorbing_clock == "updates":
            offset.update_absorbing(1)
            return
        if sample is None:
            raise ValueError(
                f"DualCOIN.observe_loss: RewardOffset(absorbing_clock={offset.absorbing_clock!r}) "
                "counts the terminal transitions of each sampled batch: pass it, "
                "observe_loss(sample)."
            )
        terminated = self._get(sample, "terminated", sample.get("next", None))
        count = int(terminated.sum())
        offset.update_absorbing(count if offset.absorbing_clock == "terminals" else min(count, 1))

    def state_dict(self) -> dict[str, Any]:
        """The counters (folds the pending batches first, so nothing pending is lost)."""
        return {"frames": self.frames, "episodes": self.episodes, "updates": self.updates}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`; batches still pending are dropped."""
        self._pending = []
        self._host.clear()
        self._pending_frames = 0
        self.frames = int(state_dict.get("frames", 0))
        self._episodes = int(state_dict.get("episodes", 0))
        self.updates = int(state_dict.get("updates", 0))
