"""Dual-COIN: the COIN controller for DQN-style learners (paper, Section 5)."""

from __future__ import annotations

import math
import warnings
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite, OneHot

from torchrl_coin._compat import TrainerHookBase
from torchrl_coin.coin.bonus import BonusRule, check_gamma, make_bonus_rule
from torchrl_coin.coin.iteration import COINIteration, OffsetTarget
from torchrl_coin.coin.triggers import Trigger, _check_nonnegative, make_trigger
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["DualCOIN"]


def _check_not_distributional(value_network: Any) -> None:
    """C51-style networks are rejected: their support cannot follow a growing offset."""
    from torchrl.modules import DistributionalQValueActor, DistributionalQValueModule

    modules = value_network.modules() if isinstance(value_network, torch.nn.Module) else []
    if any(isinstance(m, (DistributionalQValueActor, DistributionalQValueModule)) for m in modules):
        raise ValueError(
            "DualCOIN: distributional value networks (C51, DistributionalDQNLoss) are not "
            "supported: the offset lowers every return by B / (1 - gamma), which moves the "
            "return distribution off the fixed support [v_min, v_max] and the projection "
            "clips it there, so the values cannot become optimistic. Use DQNLoss with a "
            "QValueActor (Double DQN, n-step returns and prioritized replay all work)."
        )


def _check_discrete(value_network: Any) -> None:
    """Raises a ``ValueError`` if the network declares a non-discrete action spec."""
    spec = getattr(value_network, "spec", None)
    if isinstance(spec, Composite):
        spec = spec.get("action", None)
    if spec is None:
        return
    if (
        not isinstance(spec, (OneHot, Categorical))
        and not getattr(spec, "domain", "") == "discrete"
    ):
        raise ValueError(
            "DualCOIN: the value network's action spec must be discrete (OneHot or "
            f"Categorical) as in DQN, got {type(spec).__name__}. COIN needs a Q-value per action."
        )


class DualCOIN(TrainerHookBase):
    r"""Dual-COIN controller: decides COIN iterations and raises a reward offset.

    Dual-COIN (paper, Section 5) makes values optimistic again by lowering the
    reward: the learner sees ``r - B`` through a :class:`~torchrl_coin.RewardOffset`
    placed in the replay buffer, and each COIN iteration raises ``B`` by a bonus
    ``b``. By Lemma 2 every Q-value drops by ``b / (1 - gamma)``, so actions that
    the greedy policy has not tried recently look optimistic.

    The three parts of an iteration are pluggable:

    * **trigger** (when): ``"dispersion"`` (footnote 5: the returns of the last
      ``window`` episodes are stable, ``std / (|mean| + 1e-5) < dispersion_threshold``,
      with at least ``min_episodes_between`` episodes since the last iteration),
      ``"one-shot"`` (the same, at most once: the reference code's effective
      behaviour) or any :class:`~torchrl_coin.coin.Trigger` object
      (:class:`~torchrl_coin.coin.TDErrorTrigger`, :class:`~torchrl_coin.coin.ScheduleTrigger`,
      :class:`~torchrl_coin.coin.AllOf`, ...);
    * **bonus rule** (how much): ``"paper"``,
      ``b_dual = (1 - gamma) / (1 - gamma^T) * max_{s in S_eta}(max_a Q - min_a Q) + eps_b``
      with ``S_eta`` a uniform sample of ``num_states`` states from the replay buffer
      and ``T = horizon``; ``"reference"``, the authors' code,
      ``0.1 * (max Q - min Q) * (1 - gamma) + eps_b`` over all Q-values of that sample;
      a number (constant bonus); or a :class:`~torchrl_coin.coin.BonusRule`;
    * **target** (where): the ``reward_offset``'s buffer ``offset``.

    Use it in a hand-written loop::

        for batch in collector:
            coin.observe(batch)            # episode returns, env steps
            replay_buffer.extend(batch)
            for _ in range(updates):
                sample = replay_buffer.sample()   # RewardOffset applies r - B here
                loss = loss_module(sample)
                coin.observe_loss(sample)  # TD errors (only read by TD-error triggers)
                ...
            coin.step()                    # maybe a COIN iteration

    or on a TorchRL :class:`~torchrl.trainers.Trainer` with :meth:`register`.

    Args:
        reward_offset (RewardOffset): the offset transform of the replay buffer.
        value_network: the Q-value network (e.g. a ``QValueActor``) that writes
            ``action_value``; used in ``no_grad`` on states from the replay buffer.
        replay_buffer: the replay buffer holding visited states (``S_eta``); may be
            ``None`` when the bonus rule reads no Q-values (a constant bonus).

    Keyword Args:
        gamma (float): discount factor of the loss, in ``[0, 1)``.
        horizon (int): the horizon ``T`` of ``b_dual`` (the env's time limit).
        eps_b (float, optional): ``eps_b`` of the bonus rules. Defaults to ``0.1``.
        dispersion_threshold (float, optional): Defaults to ``0.05``.
        window (int, optional): dispersion window, at least 2. Defaults to ``10``.
        min_episodes_between (int, optional): Defaults to ``10``.
        bonus_rule (str, float or BonusRule, optional): Defaults to ``"reference"``
            (see "Defaults" below).
        initial_offset (float, optional): the offset set at construction. ``None``
            (default) means ``eps_b``, as the reference code starts its cumulative
            bonus at ``eps_b``.
        trigger (str or Trigger, optional): Defaults to ``"one-shot"`` (see "Defaults").
        num_states (int, optional): size of the ``S_eta`` sample. Defaults to ``1024``.
        max_offset (float, optional): a guard: the offset never exceeds it (a bonus
            that would cross it is cut; at the limit iterations stop). Defaults to no limit.
        max_offset_ratio (float, optional): a guard relative to the reward scale: the
            offset never exceeds ``max_offset_ratio * max |r|``, with ``max |r|`` the
            largest absolute raw reward observed so far. With ratio 1, shifted rewards
            never fall below ``-2 max |r|``: the offset stays within the reward range
            instead of drowning it (the runaway seen when a stuck agent keeps firing
            the dispersion trigger). Defaults to no limit.
        seed (int, optional): seed of the controller's own generator for state
            sampling (kept in ``state_dict``). Defaults to ``0``.
        episode_reward_key, done_key, reward_key, terminated_key, td_error_key,
        action_value_key (NestedKey, optional): TorchRL's defaults
            (``("next", "episode_reward")``, ``("next", "done")``, ``("next", "reward")``,
            ``("next", "terminated")``, ``"td_error"``, ``"action_value"``).

    Defaults (chosen from ``benchmarks/coin_defaults.py``, see its README): one COIN
    iteration once the returns are stable (``trigger="one-shot"``, the reference code's
    effective behaviour) with the reference code's bonus rule, used with the
    terminal-consistent ``RewardOffset(terminal_correction=True, gamma=...)`` and
    :class:`~torchrl_coin.objectives.AllActionDQNLoss` with ``other_actions_weight=0.3``
    (seeds 0-4, the seeds they were chosen on: MountainCar-v0 -97.6, CartPole-v1 3 of 5
    seeds at 475 or more; held-out seeds 5-9: -103.5 and 0 of 5, mean 373.7).
    Continual iterations (``trigger="dispersion"``) keep raising the offset whenever returns are stable, also
    when the agent is stuck or has solved the task; if you use them, add a guard
    (``max_offset_ratio=1.0``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> offset = RewardOffset()
        >>> coin = DualCOIN(offset, None, None, gamma=0.99, horizon=500, bonus_rule=0.5,
        ...                 window=2, min_episodes_between=2)
        >>> round(float(offset.offset), 4)  # starts at eps_b
        0.1
        >>> batch = TensorDict({"next": {
        ...     "episode_reward": torch.tensor([[20.0], [0.0], [20.2]]),
        ...     "done": torch.tensor([[True], [False], [True]]),
        ...     "reward": torch.ones(3, 1), "terminated": torch.zeros(3, 1, dtype=torch.bool)}},
        ...     batch_size=[3])
        >>> coin.observe(batch)
        >>> coin.step(), coin.iterations, round(float(offset.offset), 4)
        (0.5, 1, 0.6)
    """

    def __init__(
        self,
        reward_offset: RewardOffset,
        value_network: Any,
        replay_buffer: Any,
        *,
        gamma: float,
        horizon: int | None,
        eps_b: float = 0.1,
        dispersion_threshold: float = 0.05,
        window: int = 10,
        min_episodes_between: int = 10,
        bonus_rule: str | float | BonusRule = "reference",
        initial_offset: float | None = None,
        trigger: str | Trigger = "one-shot",
        num_states: int = 1024,
        max_offset: float | None = None,
        max_offset_ratio: float | None = None,
        seed: int = 0,
        episode_reward_key: NestedKey = ("next", "episode_reward"),
        done_key: NestedKey = ("next", "done"),
        reward_key: NestedKey = ("next", "reward"),
        terminated_key: NestedKey = ("next", "terminated"),
        td_error_key: NestedKey = "td_error",
        action_value_key: NestedKey = "action_value",
    ) -> None:
        if not isinstance(reward_offset, RewardOffset):
            raise ValueError(
                "DualCOIN: reward_offset must be a torchrl_coin.RewardOffset (the transform of "
                f"your replay buffer), got {type(reward_offset).__name__}."
            )
        self.gamma = check_gamma("DualCOIN", gamma)
        if reward_offset.gamma is not None and not math.isclose(reward_offset.gamma, self.gamma):
            raise ValueError(
                f"DualCOIN: gamma={gamma} differs from the RewardOffset's gamma="
                f"{reward_offset.gamma}; use the loss's discount factor for both."
            )
        eps_b = _check_nonnegative("DualCOIN", "eps_b", eps_b)
        if horizon is not None and (
            isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1
        ):
            raise ValueError(f"DualCOIN: horizon must be an integer >= 1, got {horizon!r}.")
        if isinstance(num_states, bool) or not isinstance(num_states, int) or num_states < 1:
            raise ValueError(f"DualCOIN: num_states must be an integer >= 1, got {num_states!r}.")
        if max_offset is not None:
            max_offset = _check_nonnegative("DualCOIN", "max_offset", max_offset)
        if max_offset_ratio is not None:
            max_offset_ratio = _check_nonnegative("DualCOIN", "max_offset_ratio", max_offset_ratio)
        _check_discrete(value_network)
        _check_not_distributional(value_network)
        trig = make_trigger(
            trigger,
            dispersion_threshold=dispersion_threshold,
            window=window,
            min_episodes_between=min_episodes_between,
        )
        rule = make_bonus_rule(bonus_rule, gamma=self.gamma, horizon=horizon, eps_b=eps_b)
        if rule.needs_q_values and (value_network is None or replay_buffer is None):
            raise ValueError(
                "DualCOIN: this bonus rule reads Q-values of visited states, so it needs the "
                "value_network and the replay_buffer; pass both, or a constant bonus_rule."
            )
        if initial_offset is None:
            initial_offset = eps_b
        initial_offset = float(initial_offset)
        if not math.isfinite(initial_offset):
            raise ValueError(f"DualCOIN: initial_offset must be finite, got {initial_offset!r}.")

        self.reward_offset = reward_offset
        self.value_network = value_network
        self.replay_buffer = replay_buffer
        self.horizon = horizon
        self.eps_b = eps_b
        self.num_states = num_states
        self.max_offset = max_offset
        self.max_offset_ratio = max_offset_ratio
        self.reward_scale = 0.0  # max |r| observed (tracked when max_offset_ratio is set)
        self.keys = {
            "episode_reward": episode_reward_key,
            "done": done_key,
            "reward": reward_key,
            "terminated": terminated_key,
            "td_error": td_error_key,
            "action_value": action_value_key,
        }
        self._next_subkeys = {
            name: key[1] if isinstance(key, tuple) and len(key) == 2 and key[0] == "next" else None
            for name, key in self.keys.items()
        }
        self.coin = COINIteration(trig, rule, OffsetTarget(reward_offset))
        self.generator = torch.Generator().manual_seed(int(seed))
        self.frames = 0
        self.episodes = 0
        self.history: list[tuple[int, float, float]] = []  # (frames, bonus, offset after)
        self._pending_sample: TensorDictBase | None = None
        with torch.no_grad():
            reward_offset.offset.fill_(initial_offset)

    # ------------------------------------------------------------ properties
    @property
    def trigger(self) -> Trigger:
        return self.coin.trigger

    @property
    def bonus_rule(self) -> BonusRule:
        return self.coin.bonus_rule

    @property
    def iterations(self) -> int:
        """Number of COIN iterations performed."""
        return self.coin.iterations

    @property
    def offset(self) -> float:
        """The current cumulative offset ``B``."""
        return float(self.reward_offset.offset)

    # ---------------------------------------------------------------- signals
    def _get(
        self, batch: TensorDictBase, name: str, nxt: TensorDictBase | None = None
    ) -> torch.Tensor:
        key = self.keys[name]
        # keys under "next" are read from the "next" sub-tensordict (one nested lookup, not four)
        sub = self._next_subkeys[name]
        value = (
            nxt.get(sub, None) if (sub is not None and nxt is not None) else batch.get(key, None)
        )
        if value is None:
            hint = {
                "episode_reward": "append torchrl.envs.RewardSum() to the env's transforms "
                "(it writes 'episode_reward'), or pass episode_reward_key=...",
                "done": "pass done_key=...",
                "reward": "pass reward_key=...",
                "terminated": "pass terminated_key=...",
            }[name]
            raise KeyError(
                f"DualCOIN.observe: key {key!r} ({name}) not found in the collected batch "
                f"(looked in the tensordict given to observe(), keys: "
                f"{sorted(map(str, batch.keys(True, True)))}); {hint}."
            )
        return value

    def observe(self, batch: TensorDictBase) -> None:
        """Reads a collected batch: env steps, rewards and the returns of episodes that ended.

        Returns are read at ``episode_reward_key`` where ``done_key`` is true, in
        storage order (so several episodes ending in one batch of a vectorised env
        all count). Raises a ``ValueError`` on a NaN or infinite reward, naming the
        frame, before any state changes.
        """
        nxt = batch.get("next", None)
        reward = self._get(batch, "reward", nxt)
        done = self._get(batch, "done", nxt)
        ep_reward = self._get(batch, "episode_reward", nxt)
        if self.reward_offset.terminal_correction:
            self._get(batch, "terminated", nxt)
        if ep_reward.shape[-1:] != (1,) or reward.shape[-1:] != (1,):
            raise ValueError(
                "DualCOIN.observe: rewards must be scalar per step (shape [..., 1]); got "
                f"reward {tuple(reward.shape)} and episode return {tuple(ep_reward.shape)}. "
                "Vector or multi-agent rewards have no single return to watch: reduce them "
                "to one reward per step (e.g. a sum transform) before COIN."
            )
        # a sum is finite when every reward is (cheap); only then is the exact check skipped
        if not math.isfinite(float(reward.sum())) and not bool(torch.isfinite(reward).all()):
            flat = (~torch.isfinite(reward)).reshape(-1).nonzero()[0].item()
            raise ValueError(
                f"DualCOIN.observe: non-finite reward {reward.reshape(-1)[flat].item()} at "
                f"frame {self.frames + flat} (position {flat} of this batch); fix the env "
                "or filter the batch before observe() and the replay buffer."
            )
        if done.shape != ep_reward.shape:
            done = done.expand_as(ep_reward) if done.numel() < ep_reward.numel() else done
        num_frames = int(batch.numel())
        if self.max_offset_ratio is not None and reward.numel():
            self.reward_scale = max(self.reward_scale, float(reward.abs().max()))
        self.frames += num_frames
        self.trigger.observe_steps(num_frames)
        if done.any():
            returns = ep_reward[done.reshape(ep_reward.shape)]
            finite = torch.isfinite(returns)
            if not finite.all():
                warnings.warn("DualCOIN.observe: skipped non-finite episode returns.", stacklevel=2)
                returns = returns[finite]
            self.episodes += int(returns.numel())
            self.trigger.observe_episodes(returns)

    def observe_loss(self, sample: TensorDictBase) -> None:
        """Reads the TD errors the loss wrote into a sampled batch (``DQNLoss`` writes
        the squared TD error at ``"td_error"``). A no-op unless the trigger uses TD errors."""
        if not self.trigger.uses_td_errors:
            return
        td = sample.get(self.keys["td_error"], None)
        if td is None:
            raise KeyError(
                f"DualCOIN.observe_loss: key {self.keys['td_error']!r} not found in the sampled "
                "batch; call observe_loss after the loss (DQNLoss writes it), or pass td_error_key=..."
            )
        self.trigger.observe_td_errors(td.detach().clamp_min(0).sqrt())

    # ------------------------------------------------------------ Q-values
    def sample_states(self, num_states: int | None = None) -> TensorDictBase | None:
        """Stored transitions for ``S_eta``: all of them when the buffer holds at most
        ``num_states``, else a uniform sample drawn with the controller's generator;
        ``None`` when the buffer is empty."""
        rb = self.replay_buffer
        n = len(rb) if rb is not None else 0
        if n == 0:
            return None
        k = num_states or self.num_states
        if n <= k:  # the whole buffer is the sample
            return rb.storage[torch.arange(n)]
        idx = torch.randint(n, (k,), generator=self.generator)
        return rb.storage[idx]

    def q_values(self) -> torch.Tensor | None:
        """Q-values ``[N, num_actions]`` of a sample of visited states (``None`` if the buffer is empty)."""
        states = self.sample_states()
        if states is None or self.value_network is None:
            return None
        in_keys = getattr(self.value_network, "in_keys", None)
        if in_keys:
            states = states.select(*in_keys, strict=False)
        device = next(iter(self.value_network.parameters()), torch.empty(0)).device
        states = states.to(device)
        with torch.no_grad():
            out = self.value_network(states)
        q = out.get(self.keys["action_value"], None)
        if q is None:
            raise KeyError(
                f"DualCOIN: the value network wrote no {self.keys['action_value']!r}; pass "
                "action_value_key=... (QValueActor writes 'action_value')."
            )
        return q.reshape(-1, q.shape[-1])

    @staticmethod
    def value_scale(q_values: torch.Tensor | None) -> float | None:
        """Mean of ``|max_a Q(s, a)|`` over the sampled states: what TD errors are compared with."""
        if q_values is None or q_values.numel() == 0:
            return None
        return float(q_values.max(-1).values.abs().mean())

    # ------------------------------------------------------------- iteration
    @property
    def offset_limit(self) -> float | None:
        """The largest offset the guards allow now (``None``: no limit)."""
        limits = []
        if self.max_offset is not None:
            limits.append(self.max_offset)
        if self.max_offset_ratio is not None:
            limits.append(self.max_offset_ratio * self.reward_scale)
        return min(limits) if limits else None

    def step(self) -> float | None:
        """Performs a COIN iteration if the trigger fires; returns the bonus added or ``None``.

        With a guard (``max_offset``, ``max_offset_ratio``), the bonus is cut so that
        the offset stays within :attr:`offset_limit`; at the limit no iteration happens.
        """
        limit = self.offset_limit
        if limit is not None and self.offset >= limit:
            return None
        before = self.offset
        bonus = self.coin.step(self.q_values, self.value_scale)
        if bonus is None:
            return None
        if limit is not None and self.offset > limit:
            with torch.no_grad():
                self.reward_offset.offset.fill_(limit)
            bonus = limit - before
            self.coin.last_bonus = bonus
        self.history.append((self.frames, bonus, self.offset))
        return bonus

    # ------------------------------------------------------------- reporting
    def metrics(self) -> dict[str, float]:
        """State for loggers: ``{"coin/offset", "coin/last_bonus", "coin/iterations", ...}``.

        Every value is a float, so ``logger.log_scalar(name, value, step)`` takes it.
        """
        out = {
            "coin/offset": self.offset,
            "coin/last_bonus": self.coin.last_bonus,
            "coin/iterations": float(self.iterations),
            "coin/episodes": float(self.episodes),
        }
        for k, v in self.trigger.metrics().items():
            out[f"coin/{k}"] = float(v)
        return out

    def log(self, logger: Any, step: int | None = None) -> None:
        """Writes :meth:`metrics` to a TorchRL logger (``logger.log_scalar``)."""
        for name, value in self.metrics().items():
            if math.isfinite(value):
                logger.log_scalar(name, value, step=step if step is not None else self.frames)

    # ------------------------------------------------------------ state
    def state_dict(self) -> dict[str, Any]:
        return {
            "offset": self.reward_offset.offset.detach().cpu().clone(),
            "coin": self.coin.state_dict(),
            "frames": self.frames,
            "episodes": self.episodes,
            "reward_scale": self.reward_scale,
            "history": [list(h) for h in self.history],
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        offset = state_dict.get("offset")
        if offset is not None:
            offset = torch.as_tensor(offset, dtype=torch.float32)
            if offset.ndim != 0 or not torch.isfinite(offset):
                raise ValueError(
                    f"DualCOIN.load_state_dict: 'offset' must be a finite scalar, got {offset!r}."
                )
        self.coin.load_state_dict(state_dict.get("coin", {}))
        self.frames = int(state_dict.get("frames", 0))
        self.episodes = int(state_dict.get("episodes", 0))
        self.reward_scale = float(state_dict.get("reward_scale", 0.0))
        self.history = [tuple(h) for h in state_dict.get("history", [])]
        gen = state_dict.get("generator")
        if gen is not None:
            self.generator.set_state(gen)
        if offset is not None:
            with torch.no_grad():
                self.reward_offset.offset.copy_(offset)

    # ------------------------------------------------------------ Trainer
    def register(self, trainer: Any, name: str = "dual_coin") -> None:
        """Registers on a TorchRL ``Trainer``: ``batch_process`` (observe), ``process_optim_batch``
        (TD errors), ``post_steps`` (step), ``pre_steps_log`` (metrics), and the module (checkpoint)."""
        trainer.register_op("batch_process", self._trainer_observe)
        if self.trigger.uses_td_errors:
            trainer.register_op("process_optim_batch", self._trainer_optim_batch)
        trainer.register_op("post_steps", self._trainer_post_steps)
        trainer.register_op("pre_steps_log", self._trainer_log)
        trainer.register_module(name, self)

    def _trainer_observe(self, batch: TensorDictBase) -> TensorDictBase:
        self.observe(batch)
        return batch

    def _trainer_optim_batch(self, sub_batch: TensorDictBase) -> TensorDictBase:
        self._consume_pending()
        self._pending_sample = sub_batch
        return sub_batch

    def _consume_pending(self) -> None:
        # the loss writes "td_error" into the sub-batch after process_optim_batch
        if self._pending_sample is not None:
            if self._pending_sample.get(self.keys["td_error"], None) is not None:
                self.observe_loss(self._pending_sample)
            self._pending_sample = None

    def _trainer_post_steps(self) -> None:
        self._consume_pending()
        self.step()

    def _trainer_log(self, batch: TensorDictBase) -> dict[str, Any]:
        out: dict[str, Any] = {k: v for k, v in self.metrics().items() if math.isfinite(v)}
        out["log_pbar"] = False
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(offset={self.offset:.4f}, iterations={self.iterations}, "
            f"trigger={type(self.trigger).__name__}, bonus_rule={type(self.bonus_rule).__name__})"
        )
