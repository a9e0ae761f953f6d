"""What :class:`~torchrl_coin.DualCOIN` reads from collected batches and learner updates."""

from __future__ import annotations

import warnings
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_coin.coin.keys import KEY_HINTS, COINKeys
from torchrl_coin.coin.probes import ValueProbe
from torchrl_coin.coin.scale import RewardScale
from torchrl_coin.coin.triggers import Trigger

__all__ = ["SignalTracker"]


class SignalTracker:
    """The controller's inputs: env steps, rewards, episode returns (:meth:`observe`) and
    learner updates with their TD errors (:meth:`observe_loss`).

    It counts ``frames``, ``episodes`` and ``updates`` (its :meth:`state_dict`) and hands
    what it reads to the parts that use it: the trigger, the scale tracker (where
    ``tracks_scale``), the probe's window of recent transitions (a converged trigger) and
    the ``RewardOffset``'s absorbing terminal value.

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
    """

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
        self.frames = 0
        self.episodes = 0
        self.updates = 0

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
        all count). Raises a ``ValueError`` on a NaN or infinite reward, naming the
        frame, before any state changes.
        """
        nxt = batch.get("next", None)
        reward = self._get(batch, "reward", nxt)
        done = self._get(batch, "done", nxt)
        ep_reward = self._get(batch, "episode_reward", nxt)
        terminated = None
        if self.reward_offset.terminal_correction or self.reads_terminated:
            terminated = self._get(batch, "terminated", nxt)
        if ep_reward.shape[-1:] != (1,) or reward.shape[-1:] != (1,):
            raise ValueError(
                "DualCOIN.observe: rewards must be scalar per step (shape [..., 1]); got "
                f"reward {tuple(reward.shape)} and episode return {tuple(ep_reward.shape)}. "
                "Vector or multi-agent rewards have no single return to watch: reduce them "
                "to one reward per step (e.g. a sum transform) before COIN."
            )
        if done.shape != ep_reward.shape:
            done = done.expand_as(ep_reward) if done.numel() < ep_reward.numel() else done
        done = done.reshape(ep_reward.shape)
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
            flat = int((~torch.isfinite(reward)).reshape(-1).nonzero()[0].item())
            raise ValueError(
                f"DualCOIN.observe: non-finite reward {reward.reshape(-1)[flat].item()} at "
                f"frame {self.frames + flat} (position {flat} of this batch); fix the env "
                "or filter the batch before observe() and the replay buffer."
            )
        num_frames = int(batch.numel())
        self.frames += num_frames
        self.trigger.observe_steps(num_frames)
        returns = None
        if any_done:
            if bad_return:
                warnings.warn("DualCOIN.observe: skipped non-finite episode returns.", stacklevel=2)
                done = done & torch.isfinite(ep_reward)
            returns = ep_reward[done]  # the second host read, only when an episode ended
            self.episodes += int(returns.numel())
            self.trigger.observe_episodes(returns)
        if self.tracks_scale:
            self.scale.observe(rewards=reward, returns=returns, terminated=terminated)
        if self.trigger.uses_convergence:
            self._keep_recent(batch)

    def _keep_recent(self, batch: TensorDictBase) -> None:
        keys = self.loss_module.in_keys if self.loss_module is not None else None
        self.probe.keep_recent(batch, self.recent, keys)

    def observe_loss(self, sample: TensorDictBase | None = None) -> None:
        """Counts one learner update; call it after each update, with the sampled batch.

        It advances the absorbing terminal value of a ``RewardOffset(terminal="absorbing")``
        by one update (with ``absorbing_clock="terminals"``, by one per terminal
        transition in ``sample``; with ``"batches"``, by one if ``sample`` holds any),
        and hands the TD errors that the loss wrote into ``sample`` (``DQNLoss`` writes
        the squared TD error at ``"td_error"``) to a trigger that reads them.
        """
        self.updates += 1
        self._advance_absorbing(sample)
        needs_td = self.trigger.uses_td_errors or (
            self.trigger.uses_convergence and self.loss_module is None
        )
        if not needs_td or sample is None:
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
        return {"frames": self.frames, "episodes": self.episodes, "updates": self.updates}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.frames = int(state_dict.get("frames", 0))
        self.episodes = int(state_dict.get("episodes", 0))
        self.updates = int(state_dict.get("updates", 0))
