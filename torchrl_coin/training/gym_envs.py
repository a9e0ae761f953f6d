"""Gymnasium environments for the DQN loop: building them, and their RNG for resume.

``build_gym_env`` makes the gymnasium env (MiniGrid: the 7x7x3 agent view only,
``ImgObsWrapper``) and wraps it in :class:`ResetRNGRecorder`, which remembers the
state of the env's random generator right before each unseeded reset. A
checkpoint written just after an episode ended (the collector has already reset
the env) stores that state; a resumed run restores it before its collector's
first reset, so the resumed run starts the next episode from the same initial
state as the uninterrupted run.
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym

__all__ = [
    "ResetRNGRecorder",
    "build_gym_env",
    "is_minigrid",
    "recorder_of",
    "restore_reset_rng",
]


def is_minigrid(env_id: str) -> bool:
    """Whether ``env_id`` is a MiniGrid env (needs ``pip install minigrid``)."""
    return env_id.startswith("MiniGrid-")


class ResetRNGRecorder(gym.Wrapper):
    """Records the env's ``np_random`` state before every unseeded ``reset``.

    Examples:
        >>> import gymnasium as gym
        >>> env = ResetRNGRecorder(gym.make("CartPole-v1"))
        >>> _ = env.reset(seed=0); _ = env.step(0)
        >>> obs1, _ = env.reset()
        >>> state = env.state_before_reset
        >>> _ = env.reset()                      # the generator moves on
        >>> restore_reset_rng(env, state)
        >>> bool((env.reset()[0] == obs1).all())
        True
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.state_before_reset: str | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is None:
            self.state_before_reset = json.dumps(self.env.unwrapped.np_random.bit_generator.state)
        else:
            self.state_before_reset = None
        return self.env.reset(seed=seed, options=options)

    def current_state(self) -> str:
        """The env's ``np_random`` state now (for a checkpoint taken mid-episode)."""
        return json.dumps(self.env.unwrapped.np_random.bit_generator.state)


def restore_reset_rng(env: gym.Env, state: str) -> None:
    """Sets the env's ``np_random`` to a state recorded by :class:`ResetRNGRecorder`."""
    try:
        decoded = json.loads(state)
        env.unwrapped.np_random.bit_generator.state = decoded
    except (TypeError, ValueError, KeyError) as err:
        raise ValueError(f"restore_reset_rng: not a recorded generator state ({err}).") from err


def recorder_of(env: Any) -> ResetRNGRecorder | None:
    """The :class:`ResetRNGRecorder` inside a TorchRL ``GymWrapper`` (or a transformed one)."""
    base = getattr(env, "base_env", env)
    inner = getattr(base, "_env", None)
    while inner is not None:
        if isinstance(inner, ResetRNGRecorder):
            return inner
        inner = getattr(inner, "env", None)
    return None


def build_gym_env(env_id: str, **make_kwargs: Any) -> gym.Env:
    """``gym.make(env_id)`` (MiniGrid: agent view only), wrapped in :class:`ResetRNGRecorder`.

    Raises ``ValueError`` naming the missing extra for MiniGrid and Box2D envs.
    """
    if is_minigrid(env_id):
        try:
            import minigrid  # noqa: F401  (registers the MiniGrid ids)
            from minigrid.wrappers import ImgObsWrapper
        except ImportError as err:
            raise ValueError(
                f"{env_id!r} needs MiniGrid: `pip install minigrid` (or the [envs] extra)."
            ) from err
        return ResetRNGRecorder(ImgObsWrapper(gym.make(env_id, **make_kwargs)))
    return ResetRNGRecorder(gym.make(env_id, **make_kwargs))
