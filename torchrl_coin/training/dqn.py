"""The DQN training loop of the recipe: TorchRL parts with COIN or a baseline strategy.

A plain TorchRL pipeline: ``GymWrapper`` + ``RewardSum``
(:func:`~torchrl_coin.training.envs.make_env`), an MLP ``QValueActor``
(:func:`~torchrl_coin.training.envs.make_q_network`), a ``Collector``, a ``ReplayBuffer``
with the strategy's reward transforms (:mod:`~torchrl_coin.training.buffer`), ``DQNLoss``
and a soft target update, with the strategy's controller (dual-COIN's
:class:`~torchrl_coin.DualCOIN`) watching the collected batches. The parts are built in
:mod:`~torchrl_coin.training._pipeline`; the strategies are builders in
:mod:`~torchrl_coin.training.strategies`; the settings are
:class:`~torchrl_coin.training.DQNConfig`. This module runs the loop: collection,
updates, COIN's controller, evaluation, logging and checkpoints.
"""

from __future__ import annotations

import contextlib
import os
import time
import warnings
from collections.abc import Callable
from typing import Any

import torch
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType

from torchrl_coin.checkpoint import save_checkpoint
from torchrl_coin.training._device import resolve_device
from torchrl_coin.training._fast import (
    FAST_COLLECTOR_KWARGS,
    import_pandas_once,
    skip_private_key_filter,
)
from torchrl_coin.training._pipeline import build_pipeline
from torchrl_coin.training.buffer import minibatches, reset_multistep_windows
from torchrl_coin.training.config import DQNConfig, config_dict
from torchrl_coin.training.denormals import flush_denormals
from torchrl_coin.training.gym_envs import recorder_of, restore_reset_rng
from torchrl_coin.training.result import RunResult
from torchrl_coin.training.run_log import RunLog
from torchrl_coin.training.state import load_resume_state

__all__ = ["train_dqn"]


def train_dqn(
    config: DQNConfig,
    *,
    progress: bool = False,
    on_episode: Callable[[int, float], None] | None = None,
    on_start: Callable[[dict[str, Any]], None] | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    checkpoint_every: int = 10_000,
    resume: bool = False,
    logger: Any = None,
    log_every: int = 100,
) -> RunResult:
    """Trains one DQN agent; returns the episode returns and COIN's history.

    Args:
        config: the run's settings.
        progress: show a tqdm progress bar.
        on_episode: called as ``on_episode(env_step, episode_return)`` when an episode ends.
        on_start: called once before the first collected batch (after a resume has
            restored the state) with the run's parts: ``{"coin": DualCOIN | None,
            "offset": RewardOffset | None, "loss": ..., "replay_buffer": ...,
            "policy": ..., "frames": int}``; for monitoring (read, don't replace them).
        checkpoint_path: where to write checkpoints (atomically; ``None``: none).
        checkpoint_every: env steps between checkpoints. A checkpoint is written at the
            first episode end (the last frame of a collected batch) after each
            ``checkpoint_every`` steps, and at the end of the run; episode ends are
            where the env's state is known (the collector has just reset it). If no
            episode ends on a batch boundary before the next multiple of
            ``checkpoint_every`` (a solved CartPole with 500-step episodes and
            ``frames_per_batch=4`` can stay out of phase for ever), a *mid-episode*
            checkpoint is written there instead.
        resume: continue from ``checkpoint_path`` (which must exist and hold a run of
            the same config). From an episode-end checkpoint on CPU the resumed run
            repeats the uninterrupted run exactly: same episodes, same COIN iterations
            (tested with SIGKILL). From a mid-episode checkpoint it is not exact: the
            interrupted episode is dropped (its partial return is never recorded; with
            n-step returns its last ``n - 1`` pending transitions are not stored) and a
            new episode starts from the env's generator as it was; a ``UserWarning``
            says so and ``RunResult.resumed_exact`` is ``False``.
        logger: a TorchRL logger (``torchrl.record.loggers.get_logger(...)``) that
            receives the episode returns, the losses averaged over ``log_every``
            updates and the controller's finite ``metrics()``
            (:mod:`~torchrl_coin.training.run_log`); ``None``: nothing is logged.
        log_every: gradient updates per logged loss point.

    Examples:
        >>> from torchrl_coin.training import DQNConfig, train_dqn
        >>> cfg = DQNConfig(total_steps=300, learning_starts=100, hidden=(16,), seed=0)
        >>> res = train_dqn(cfg)
        >>> len(res.episode_returns) > 0, res.iterations >= 0
        (True, True)
    """
    config.validate()
    device = resolve_device(config.device)
    if device.type == "meta":
        raise ValueError(
            "train_dqn: device='meta' holds no data, so nothing can be trained on it; use "
            "'cpu' or 'cuda' (build_pipeline places the parts on 'meta' for inspection)."
        )
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"train_dqn: device={config.device!r}, but torch.cuda.is_available() is False "
            "(no GPU, or a CPU-only torch build); use device='cpu' (--device cpu) or 'auto'."
        )
    # fast path: flush float subnormals for the run (Adam's decaying moments otherwise
    # slow its step down; see torchrl_coin.training.denormals); the plain path
    # leaves the thread's mode as the caller set it
    with flush_denormals() if config.fast else contextlib.nullcontext():
        return _train(
            config,
            progress=progress,
            on_episode=on_episode,
            on_start=on_start,
            checkpoint_path=checkpoint_path,
            checkpoint_every=checkpoint_every,
            resume=resume,
            logger=logger,
            log_every=log_every,
        )


def _train(
    config: DQNConfig,
    *,
    progress: bool,
    on_episode: Callable[[int, float], None] | None,
    on_start: Callable[[dict[str, Any]], None] | None,
    checkpoint_path: str | os.PathLike | None,
    checkpoint_every: int,
    resume: bool,
    logger: Any,
    log_every: int,
) -> RunResult:
    """The body of :func:`train_dqn` (its arguments, the config validated)."""
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise ValueError(
            f"train_dqn: checkpoint_every must be an integer >= 1, got {checkpoint_every!r}."
        )
    saved: dict[str, Any] | None = None
    if resume:
        if checkpoint_path is None:
            raise ValueError("train_dqn: resume=True needs checkpoint_path.")
        saved = load_resume_state(checkpoint_path, config)
    if config.fast:
        import_pandas_once()
    torch.set_num_threads(config.num_threads)
    torch.manual_seed(config.seed)
    p = build_pipeline(config)
    env, rb, coin, norm = p.env, p.rb, p.coin, p.norm
    parts = p.parts()
    run_log = RunLog(logger, log_every=log_every, controller=coin) if logger is not None else None

    episode_steps: list[int] = []
    episode_returns: list[float] = []
    eval_steps: list[int] = []
    eval_returns: list[float] = []
    frames = 0
    update_debt = 0.0
    if saved is not None:
        parts.load_state_dict(saved["parts"])
        frames = int(saved["frames"])
        update_debt = float(saved["update_debt"])
        episode_steps = [int(x) for x in saved["episode_steps"]]
        episode_returns = [float(x) for x in saved["episode_returns"]]
        eval_steps = [int(x) for x in saved["eval_steps"]]
        eval_returns = [float(x) for x in saved["eval_returns"]]
        # the env's generator as it was before the reset that began the current episode:
        # the collector's first reset below starts that same episode again
        recorder = recorder_of(env)
        if recorder is not None and saved["env_rng"] is not None:
            restore_reset_rng(recorder, saved["env_rng"])
        if not saved["episode_boundary"] and frames < config.total_steps:
            # mid-episode: the collector starts a new episode; the n-step window of the
            # interrupted one must not be joined to it
            reset_multistep_windows(rb)
            warnings.warn(
                f"train_dqn: resuming from a mid-episode checkpoint (env step {frames}): the "
                "interrupted episode is dropped and a new one starts, so the run from here "
                "is not identical to an uninterrupted one.",
                UserWarning,
                stacklevel=3,
            )
    saved_finished = frames >= config.total_steps
    remaining = config.total_steps - frames
    collector = None
    on_cpu = p.device.type == "cpu"
    if remaining > 0:
        # the policy acts on its device; the env and the collected batches stay on the CPU
        placement = {} if on_cpu else {"policy_device": p.device, "storing_device": "cpu"}
        collector = Collector(
            env,
            p.policy,
            frames_per_batch=config.frames_per_batch,
            total_frames=remaining,
            auto_register_policy_transforms=False,
            exploration_type=ExplorationType.RANDOM,
            **placement,
            **(FAST_COLLECTOR_KWARGS if config.fast else {}),
        )
        if config.fast:
            skip_private_key_filter(collector, env)
    if saved is not None:
        torch.set_rng_state(saved["torch_rng"])  # after everything that draws at construction
    if on_start is not None:
        on_start(
            {
                "coin": coin,
                "offset": p.offset,
                "loss": p.loss,
                "replay_buffer": rb,
                "policy": p.policy,
                "frames": frames,
            }
        )
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=config.total_steps, initial=frames, desc=f"{config.env_id} {config.strategy}"
        )

    def save(path: str | os.PathLike, last_done: bool) -> None:
        recorder = recorder_of(env)
        env_rng = None
        if recorder is not None:
            # at an episode end: the state before the reset the collector just did (the
            # resumed collector redoes it); mid-episode: the generator as it is now
            env_rng = recorder.state_before_reset if last_done else recorder.current_state()
        state = {
            "config": config_dict(config),
            "frames": frames,
            "update_debt": update_debt,
            "episode_steps": list(episode_steps),
            "episode_returns": list(episode_returns),
            "eval_steps": list(eval_steps),
            "eval_returns": list(eval_returns),
            "parts": parts.state_dict(),
            "torch_rng": torch.get_rng_state(),
            "env_rng": env_rng,
            "episode_boundary": bool(last_done),
        }
        save_checkpoint(path, state)

    update, explore, evaluator = p.update, p.explore, p.evaluator
    next_checkpoint = (frames // checkpoint_every + 1) * checkpoint_every
    next_eval = (frames // config.eval_every + 1) * config.eval_every if evaluator else None
    eval_time = 0.0
    start = time.perf_counter()
    for batch in collector if collector is not None else ():
        batch = batch.reshape(-1)
        n = batch.numel()
        if coin is not None:
            coin.observe(batch)
        if norm is not None:
            norm.observe(batch)
        done = batch.get(("next", "done")).reshape(-1)
        if done.any():
            rets = batch.get(("next", "episode_reward")).reshape(-1)
            for i in done.nonzero().reshape(-1).tolist():
                episode_steps.append(frames + i + 1)
                episode_returns.append(float(rets[i]))
                if on_episode is not None:
                    on_episode(frames + i + 1, float(rets[i]))
                if run_log is not None:
                    run_log.episode(frames + i + 1, float(rets[i]))
        keys = p.stored_keys
        rb.extend(batch if keys is None else batch.select(*keys, strict=False))
        frames += n
        if frames >= config.learning_starts:
            update_debt += config.updates_per_frame * n
            num_updates = int(update_debt)
            update_debt -= num_updates
            for sample in minibatches(
                rb, num_updates, config.batch_size, config.fast, split=not config.prioritized
            ):
                if not on_cpu:  # the buffer is on the CPU, the learner on its device
                    sample = sample.to(p.device, non_blocking=True)
                loss_td = update(sample)  # writes the TD errors into sample
                if config.prioritized:
                    rb.update_tensordict_priority(sample if on_cpu else sample.to("cpu"))
                if coin is not None:
                    coin.observe_loss(sample)
                if run_log is not None:
                    run_log.update(loss_td, frames)
        if coin is not None:
            coin.step()
        if explore is not None:
            explore.step(n)
        if evaluator is not None and frames >= next_eval:
            t_eval = time.perf_counter()
            eval_steps.append(frames)
            eval_returns.append(evaluator.evaluate(len(eval_steps)))
            eval_time += time.perf_counter() - t_eval
            next_eval = (frames // config.eval_every + 1) * config.eval_every
        if checkpoint_path is not None and frames >= next_checkpoint:
            last_done = bool(done[-1])
            # no aligned episode end for a whole interval: a mid-episode checkpoint
            if last_done or frames >= next_checkpoint + checkpoint_every:
                save(checkpoint_path, last_done)
                next_checkpoint = (frames // checkpoint_every + 1) * checkpoint_every
        if bar is not None:
            bar.update(n)
            if episode_returns:
                post = {"return": f"{sum(episode_returns[-10:]) / len(episode_returns[-10:]):.1f}"}
                if coin is not None:
                    post["B"] = f"{coin.offset:.2f}"
                bar.set_postfix(post, refresh=False)
    wall = time.perf_counter() - start
    if run_log is not None and collector is not None:
        run_log.flush(frames)
    if collector is not None:
        collector.shutdown()
        if checkpoint_path is not None:
            save(checkpoint_path, False)  # the finished run (resuming it trains nothing more)
    if evaluator is not None:
        evaluator.close()
    if bar is not None:
        bar.close()
    return RunResult(
        config=config,
        episode_steps=episode_steps,
        episode_returns=episode_returns,
        coin_history=list(coin.history) if coin is not None else [],
        final_offset=float(p.offset.offset) if p.offset is not None else 0.0,
        iterations=coin.iterations if coin is not None else 0,
        wall_time=wall,
        eval_steps=eval_steps,
        eval_returns=eval_returns,
        resumed_at=int(saved["frames"]) if saved is not None else None,
        resumed_exact=saved is None or bool(saved["episode_boundary"]) or saved_finished,
        eval_time=eval_time,
    )
