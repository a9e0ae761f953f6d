"""The env and the Q-network of the DQN recipe, built from TorchRL parts."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from torchrl.envs import (
    Compose,
    DTypeCastTransform,
    FlattenObservation,
    GymWrapper,
    RenameTransform,
    RewardSum,
    StepCounter,
    TransformedEnv,
)
from torchrl.modules import MLP, QValueActor

from torchrl_coin.training.gym_envs import build_gym_env, is_minigrid

__all__ = ["env_horizon", "make_env", "make_q_network"]


def env_horizon(env_id: str) -> int | None:
    """The episode time limit of ``env_id`` (``None`` if it has none).

    Gymnasium's registered ``max_episode_steps``; MiniGrid envs register none and
    truncate at their own ``max_steps``, which is read from the env.
    """
    if is_minigrid(env_id):
        from minigrid.minigrid_env import MiniGridEnv

        env = build_gym_env(env_id)
        try:
            unwrapped = env.unwrapped
            assert isinstance(unwrapped, MiniGridEnv)  # every MiniGrid- id registers one
            return int(unwrapped.max_steps)
        finally:
            env.close()
    try:
        return gym.spec(env_id).max_episode_steps
    except gym.error.Error:
        return None


def make_env(
    env_id: str, seed: int = 0, *, step_counter: bool = True, **gym_kwargs: Any
) -> TransformedEnv:
    """A TorchRL ``GymWrapper`` of ``env_id`` with ``StepCounter`` and ``RewardSum``.

    Time limits are truncation, never termination. MiniGrid envs observe the 7x7x3
    agent view, flattened to 147 floats (``FlattenObservation`` + ``DTypeCastTransform``),
    as the authors' code does. ``step_counter=False`` leaves out the ``StepCounter``
    (the loop reads no ``step_count``; the env's own time limit still truncates).
    ``gym_kwargs`` go to ``GymWrapper`` (e.g. ``categorical_action_encoding``). The
    gymnasium env is wrapped in :class:`~torchrl_coin.training.gym_envs.ResetRNGRecorder`
    (what resuming from a checkpoint needs).

    Examples:
        >>> from torchrl_coin.training import make_env
        >>> env = make_env("CartPole-v1", seed=0)
        >>> td = env.rollout(5)
        >>> td["observation"].shape, td["next", "episode_reward"][-1].item()
        (torch.Size([5, 4]), 5.0)
    """
    try:
        gym_env = build_gym_env(env_id)
    except ValueError:
        raise
    except Exception as err:  # gymnasium raises several error types for unknown ids
        raise ValueError(
            f"make_env: cannot create {env_id!r} ({type(err).__name__}: {err}). Check the id; "
            "LunarLander needs `pip install box2d`, MiniGrid envs `pip install minigrid`."
        ) from err
    space = gym_env.action_space
    if not isinstance(space, gym.spaces.Discrete):
        gym_env.close()
        raise ValueError(
            f"make_env: {env_id!r} has {type(space).__name__} actions ({space}); DQN needs "
            "discrete actions (a gymnasium Discrete space): pick an env with discrete actions."
        )
    base = GymWrapper(gym_env, **gym_kwargs)
    parts: list = []
    if is_minigrid(env_id):
        parts += [  # TorchRL names a uint8 image observation "pixels"
            RenameTransform(["pixels"], ["observation"]),
            FlattenObservation(-3, -1, in_keys=["observation"]),
            DTypeCastTransform(torch.uint8, torch.float32, in_keys=["observation"]),
        ]
    if step_counter:
        parts.append(StepCounter())
    parts.append(RewardSum())
    env = TransformedEnv(base, Compose(*parts))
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


def _env_kwargs(fast: bool) -> dict[str, Any]:
    """Fast path: integer actions (same env) and no ``StepCounter`` (nobody reads it)."""
    return {"categorical_action_encoding": True, "step_counter": False} if fast else {}
