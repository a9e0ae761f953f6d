"""A DQN training loop built from TorchRL parts, with COIN or a baseline strategy.

This is the loop behind the command line and the benchmarks. It is a plain
TorchRL pipeline: ``GymEnv`` + ``StepCounter`` + ``RewardSum``, an MLP
``QValueActor``, a ``Collector``, ``ReplayBuffer(LazyTensorStorage,
transform=RewardOffset)``, ``DQNLoss`` and a soft target update, with
:class:`~torchrl_coin.DualCOIN` watching the collected batches.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import TargetNetUpdater

from torchrl_coin.coin.dual import DualCOIN
from torchrl_coin.coin.triggers import Trigger
from torchrl_coin.training._fast import (
    FastDQNLoss,
    LeafwiseTensorStorage,
    lean_greedy_policy,
    skip_private_key_filter,
)
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = [
    "STRATEGIES",
    "DQNConfig",
    "PolyakUpdate",
    "RunResult",
    "config_dict",
    "env_horizon",
    "make_env",
    "make_q_network",
    "train_dqn",
]

#: strategies the loop knows: greedy dual-COIN, annealed epsilon-greedy, and the
#: reward-shift baseline (a constant offset with annealed epsilon-greedy).
STRATEGIES = ("dual-coin", "egreedy", "reward-shift")


@dataclass
class DQNConfig:
    """Settings of one DQN run. Defaults follow the authors' reference code where it has one."""

    env_id: str = "CartPole-v1"
    """Gymnasium environment id."""
    strategy: str = "dual-coin"
    """One of ``STRATEGIES``."""
    total_steps: int = 50_000
    """Environment steps to train for."""
    seed: int = 0
    """Seed of torch, the env and the controller."""
    gamma: float = 0.99
    """Discount factor."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 32
    """Minibatch size."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer sizes of the Q-network MLP."""
    buffer_size: int = 100_000
    """Replay buffer capacity."""
    learning_starts: int = 1_000
    """Environment steps before the first gradient step."""
    frames_per_batch: int = 1
    """Frames collected between two rounds of updates. ``1`` (default) acts with the
    freshest network, as the reference does; ``k > 1`` runs ``k * updates_per_frame``
    updates after every ``k`` frames (same update ratio, cheaper per frame, but the
    acting policy is up to ``k - 1`` updates stale)."""
    updates_per_frame: float = 1.0
    """Gradient steps per environment step."""
    tau: float = 0.005
    """Polyak rate of the target network (0.995 decay, as the reference)."""
    eps_init: float = 1.0
    """Epsilon-greedy start (egreedy and reward-shift)."""
    eps_end: float = 0.05
    """Epsilon-greedy end."""
    eps_fraction: float = 0.2
    """Fraction of ``total_steps`` over which epsilon anneals."""
    shift: float = 0.5
    """Reward-shift baseline's constant offset (Sun et al. 2022, as the reference)."""
    # --- dual-COIN ---
    terminal_correction: bool = True
    """Terminal-consistent offset (see the docs); ``False`` is the paper's plain ``r - B``."""
    bonus_rule: str | float = "paper"
    """``"paper"``, ``"reference"`` or a constant."""
    trigger: str | Trigger = "dispersion"
    """``"dispersion"``, ``"one-shot"`` or a Trigger object."""
    eps_b: float = 0.1
    dispersion_threshold: float = 0.05
    window: int = 10
    min_episodes_between: int = 10
    max_offset: float | None = None
    max_offset_ratio: float | None = None
    """DualCOIN guard: offset at most this multiple of ``max |r|`` (None: no guard)."""
    num_threads: int = 1
    """torch threads (1 is fastest for small MLPs and lets two runs share 2 cores)."""
    fast: bool = True
    """Fast paths with the same algorithm (see ``benchmarks/results/throughput``): the
    :class:`~torchrl_coin.training._fast.FastDQNLoss` shortcut of ``DQNLoss``, fused
    Adam, integer action encoding, a lean greedy acting module, only the keys the loss reads kept in the replay buffer, stored through
    :class:`~torchrl_coin.training._fast.LeafwiseTensorStorage`, the updates of one
    collected batch drawn in one ``rb.sample`` call, collector bookkeeping off.
    ``False`` runs the plain TorchRL pipeline (same targets, unfused Adam)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form tags written to the result (not read by the loop)."""

    def validate(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(
                f"DQNConfig: unknown strategy {self.strategy!r}; choose one of {STRATEGIES}."
            )
        for name in ("total_steps", "batch_size", "buffer_size", "frames_per_batch"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"DQNConfig: {name} must be an integer >= 1, got {v!r}.")
        if not (0.0 <= self.gamma < 1.0):
            raise ValueError(f"DQNConfig: gamma must be in [0, 1), got {self.gamma!r}.")
        if not (0.0 < self.tau <= 1.0):
            raise ValueError(f"DQNConfig: tau must be in (0, 1], got {self.tau!r}.")
        if self.updates_per_frame < 0:
            raise ValueError(
                f"DQNConfig: updates_per_frame must be >= 0, got {self.updates_per_frame!r}."
            )


@dataclass
class RunResult:
    """What a run produced: episode returns with the env step at which each ended."""

    config: DQNConfig
    episode_steps: list[int]
    episode_returns: list[float]
    coin_history: list[tuple[int, float, float]]
    final_offset: float
    iterations: int
    wall_time: float

    @property
    def steps_per_second(self) -> float:
        return self.config.total_steps / max(self.wall_time, 1e-9)

    def last_mean(self, n: int = 10) -> float:
        """Mean return of the last ``n`` episodes (``nan`` if none ended)."""
        tail = self.episode_returns[-n:]
        return sum(tail) / len(tail) if tail else float("nan")


class PolyakUpdate(TargetNetUpdater):
    """Soft target update ``target <- (1 - tau) * target + tau * source`` in one fused call.

    Same update as TorchRL's ``SoftUpdate(loss, tau=tau)``, done with
    ``torch._foreach_lerp_`` over all parameters at once instead of a loop over
    tensordict leaves (measured: 0.28 ms -> 0.015 ms per update for a 2x256 MLP on
    2 CPU cores, see benchmarks/).
    """

    def __init__(self, loss_module: DQNLoss, *, tau: float) -> None:
        if not (0.0 < tau <= 1.0):
            raise ValueError(f"PolyakUpdate: tau must be in (0, 1], got {tau!r}.")
        super().__init__(loss_module)
        self.tau = float(tau)
        self._pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def _step(self, p_source: torch.Tensor, p_target: torch.Tensor) -> None:  # pragma: no cover
        p_target.data.lerp_(p_source.data, self.tau)

    def _collect_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        if not self.initialized:
            self.init_()
        src, dst = [], []
        for key in self._sources.keys(True, True):
            key = (key,) if isinstance(key, str) else key
            src.append(self._sources.get(key).data)
            dst.append(self._targets.get(("target_" + key[0], *key[1:])).data)
        return src, dst

    def step(self) -> None:
        if self._pairs is None:
            self._pairs = self._collect_pairs()
        src, dst = self._pairs
        torch._foreach_lerp_(dst, src, self.tau)


def env_horizon(env_id: str) -> int | None:
    """The time limit that gymnasium registers for ``env_id`` (``None`` if it has none)."""
    import gymnasium as gym

    try:
        return gym.spec(env_id).max_episode_steps
    except gym.error.Error:
        return None


def make_env(
    env_id: str, seed: int = 0, *, step_counter: bool = True, **gym_kwargs: Any
) -> TransformedEnv:
    """``GymEnv(env_id)`` with ``StepCounter`` and ``RewardSum`` (time limits are truncation).

    ``step_counter=False`` leaves out the ``StepCounter`` (the loop reads no
    ``step_count``; gymnasium's own time limit still truncates).
    """
    try:
        base = GymEnv(env_id, **gym_kwargs)
    except Exception as err:  # gymnasium raises several error types for unknown ids
        raise ValueError(
            f"make_env: cannot create {env_id!r} ({type(err).__name__}: {err}). Check the id; "
            "LunarLander needs `pip install box2d`, MiniGrid envs `pip install minigrid`."
        ) from err
    env = TransformedEnv(base, Compose(*([StepCounter()] if step_counter else []), RewardSum()))
    env.set_seed(seed)
    return env


def make_q_network(env: TransformedEnv, hidden: tuple[int, ...] = (256, 256)) -> QValueActor:
    """An MLP ``QValueActor`` for the env's observation and discrete action spec."""
    action_spec = env.action_spec
    num_actions = action_spec.space.n
    mlp = MLP(out_features=num_actions, num_cells=list(hidden), activation_class=torch.nn.ReLU)
    actor = QValueActor(mlp, in_keys=["observation"], spec=action_spec)
    with torch.no_grad():
        actor(env.fake_tensordict())
    return actor


def train_dqn(
    config: DQNConfig,
    *,
    progress: bool = False,
    on_episode: Callable[[int, float], None] | None = None,
) -> RunResult:
    """Trains one DQN agent; returns the episode returns and COIN's history.

    Args:
        config: the run's settings.
        progress: show a tqdm progress bar.
        on_episode: called as ``on_episode(env_step, episode_return)`` when an episode ends.
    """
    config.validate()
    if config.fast:
        _import_pandas_once()
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    env = make_env(config.env_id, config.seed, **_env_kwargs(config.fast))
    horizon = env_horizon(config.env_id)
    qnet = make_q_network(env, config.hidden)

    # what acts in the collector: the Q-network's greedy action (a lean module on the fast path)
    actor = (lean_greedy_policy(qnet) if config.fast else None) or qnet
    use_coin = config.strategy == "dual-coin"
    use_eps = config.strategy in ("egreedy", "reward-shift")
    if config.strategy == "reward-shift":
        offset = RewardOffset(config.shift)
    else:
        offset = RewardOffset(
            0.0,
            terminal_correction=use_coin and config.terminal_correction,
            gamma=config.gamma if use_coin and config.terminal_correction else None,
        )
    if use_eps:
        greedy = EGreedyModule(
            env.action_spec,
            eps_init=config.eps_init,
            eps_end=config.eps_end,
            annealing_num_steps=max(1, int(config.eps_fraction * config.total_steps)),
        )
        policy = TensorDictSequential(actor, greedy)
    else:
        greedy = None
        policy = actor

    rb = ReplayBuffer(
        storage=(LeafwiseTensorStorage if config.fast else LazyTensorStorage)(config.buffer_size),
        # fast path: the batch size is given to each sample() (one call may draw several)
        batch_size=None if config.fast else config.batch_size,
        transform=offset if (use_coin or config.strategy == "reward-shift") else None,
    )
    loss_cls = FastDQNLoss if config.fast else DQNLoss
    loss = loss_cls(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=config.gamma)
    updater = PolyakUpdate(loss, tau=config.tau)
    optim = torch.optim.Adam(loss.parameters(), lr=config.lr, **_adam_kwargs(config.fast))
    # what the replay buffer stores: the keys the loss and the offset read (fast path)
    stored_keys = _stored_keys(loss, offset) if config.fast else None

    coin = None
    if use_coin:
        coin = DualCOIN(
            offset,
            qnet,
            rb,
            gamma=config.gamma,
            horizon=horizon,
            eps_b=config.eps_b,
            dispersion_threshold=config.dispersion_threshold,
            window=config.window,
            min_episodes_between=config.min_episodes_between,
            bonus_rule=config.bonus_rule,
            trigger=config.trigger,
            max_offset=config.max_offset,
            max_offset_ratio=config.max_offset_ratio,
            seed=config.seed,
        )

    collector = Collector(
        env,
        policy,
        frames_per_batch=config.frames_per_batch,
        total_frames=config.total_steps,
        auto_register_policy_transforms=False,
        exploration_type=ExplorationType.RANDOM,
        **(_FAST_COLLECTOR_KWARGS if config.fast else {}),
    )
    if config.fast:
        skip_private_key_filter(collector, env)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.total_steps, desc=f"{config.env_id} {config.strategy}")

    episode_steps: list[int] = []
    episode_returns: list[float] = []
    frames = 0
    update_debt = 0.0
    start = time.perf_counter()
    for batch in collector:
        batch = batch.reshape(-1)
        n = batch.numel()
        if coin is not None:
            coin.observe(batch)
        done = batch.get(("next", "done")).reshape(-1)
        if done.any():
            rets = batch.get(("next", "episode_reward")).reshape(-1)
            for i in done.nonzero().reshape(-1).tolist():
                episode_steps.append(frames + i + 1)
                episode_returns.append(float(rets[i]))
                if on_episode is not None:
                    on_episode(frames + i + 1, float(rets[i]))
        rb.extend(batch if stored_keys is None else batch.select(*stored_keys))
        frames += n
        if frames >= config.learning_starts:
            update_debt += config.updates_per_frame * n
            num_updates = int(update_debt)
            update_debt -= num_updates
            for sample in _minibatches(rb, num_updates, config.batch_size, config.fast):
                loss_td = loss(sample)
                optim.zero_grad(set_to_none=True)
                loss_td["loss"].backward()
                optim.step()
                updater.step()
                if coin is not None:
                    coin.observe_loss(sample)
        if coin is not None:
            coin.step()
        if greedy is not None:
            greedy.step(n)
        if bar is not None:
            bar.update(n)
            if episode_returns:
                post = {"return": f"{sum(episode_returns[-10:]) / len(episode_returns[-10:]):.1f}"}
                if coin is not None:
                    post["B"] = f"{coin.offset:.2f}"
                bar.set_postfix(post, refresh=False)
    wall = time.perf_counter() - start
    collector.shutdown()
    if bar is not None:
        bar.close()
    return RunResult(
        config=config,
        episode_steps=episode_steps,
        episode_returns=episode_returns,
        coin_history=list(coin.history) if coin is not None else [],
        final_offset=float(offset.offset)
        if (use_coin or config.strategy == "reward-shift")
        else 0.0,
        iterations=coin.iterations if coin is not None else 0,
        wall_time=wall,
    )


def config_dict(config: DQNConfig) -> dict[str, Any]:
    """A JSON-friendly dict of a config (triggers are written by class name)."""
    out = dataclasses.asdict(config)
    if isinstance(config.trigger, Trigger):
        out["trigger"] = type(config.trigger).__name__
    out["hidden"] = list(config.hidden)
    return {
        k: (v if not (isinstance(v, float) and math.isnan(v)) else None) for k, v in out.items()
    }


# ------------------------------------------------------------------ fast-path helpers
#: collector options of the fast path: the loop consumes each batch (``coin.observe``,
#: ``rb.extend``) before the next one, so the collector may hand out its own buffer
#: (``return_same_td``) and skip the trajectory ids nobody reads.
_FAST_COLLECTOR_KWARGS: dict[str, Any] = {
    "return_same_td": True,
    "track_traj_ids": False,
    "trust_policy": True,
}


def _env_kwargs(fast: bool) -> dict[str, Any]:
    """Fast path: integer actions (same env) and no ``StepCounter`` (nobody reads it)."""
    return {"categorical_action_encoding": True, "step_counter": False} if fast else {}


def _adam_kwargs(fast: bool) -> dict[str, Any]:
    """``fused=True`` on the fast path (one kernel for all parameters: 0.76 -> 0.15 ms)."""
    return {"fused": True} if fast else {}


def _stored_keys(loss: DQNLoss, offset: RewardOffset) -> list:
    """The keys the replay buffer must keep: what ``DQNLoss`` reads, plus the offset's keys.

    The collector also writes ``step_count``, ``episode_reward``, ``truncated`` and
    the collector's own keys; nobody reads them from the buffer, and each extra key
    costs time in every ``extend`` and ``sample``.
    """
    keys = {_unravel(k) for k in loss.in_keys}
    keys.add(("next", "terminated"))
    for k in offset.in_keys:
        keys.add(offset._transition_key(k))
    return sorted(keys, key=str)


def _unravel(key: Any) -> Any:
    return key if isinstance(key, str) else tuple(key) if len(key) > 1 else key[0]


def _minibatches(rb: ReplayBuffer, num_updates: int, batch_size: int, fast: bool):
    """``num_updates`` minibatches of ``batch_size``.

    Fast path: one ``rb.sample(num_updates * batch_size)`` split in ``num_updates``
    parts. The sampler draws uniformly with replacement and the buffer and the
    offset do not change during one round of updates, so this is the same
    distribution as ``num_updates`` separate calls, with one call's overhead.
    """
    if num_updates <= 0:
        return
    if not fast:
        for _ in range(num_updates):
            yield rb.sample()
        return
    if num_updates == 1:
        yield rb.sample(batch_size)
        return
    yield from rb.sample(num_updates * batch_size).split(batch_size)


_PANDAS_TRIED = False


def _import_pandas_once() -> None:
    """Imports pandas if installed: ``TensorDict.from_any`` (run on every output of a
    ``TensorDictModule``) calls ``importlib.util.find_spec("pandas")``, which is
    much cheaper once the module is in ``sys.modules``."""
    global _PANDAS_TRIED
    if not _PANDAS_TRIED:
        _PANDAS_TRIED = True
        with contextlib.suppress(ImportError):
            import pandas  # noqa: F401
