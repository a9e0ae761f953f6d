"""Cheap environments for the transform tests: BridgeEnv (pure torch), optionally with a Bounded reward spec."""

from __future__ import annotations

import functools
import multiprocessing

import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import ParallelEnv, SerialEnv, TransformedEnv

from torchrl_coin.envs import BridgeEnv
from torchrl_coin.envs.bridge import FALL_REWARD, NEW_GOAL_REWARD

#: every reward BridgeEnv can pay (falls, goals, a 0 step)
BRIDGE_REWARDS = (-10.0, 0.0, 10.0, 30.0, 40.0)
REWARD_LOW, REWARD_HIGH = FALL_REWARD, NEW_GOAL_REWARD

# fork starts a worker in well under a second; spawn re-imports torch (about 10 s)
MP_START = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


def bridge(bounded: bool = False, seed: int = 0) -> BridgeEnv:
    """A 7-column BridgeEnv; ``bounded=True`` declares its reward range as a Bounded spec."""
    env = BridgeEnv(7, seed=seed)
    if bounded:
        env.reward_spec = Bounded(REWARD_LOW, REWARD_HIGH, shape=(1,), dtype=torch.float32)
    return env


def transformed(make_transform, bounded: bool = False, seed: int = 0) -> TransformedEnv:
    return TransformedEnv(bridge(bounded, seed), make_transform())


def serial_of_transformed(make_transform, bounded: bool = False) -> SerialEnv:
    return SerialEnv(2, functools.partial(transformed, make_transform, bounded))


def parallel_of_transformed(make_transform, bounded: bool = False) -> ParallelEnv:
    return ParallelEnv(
        2, functools.partial(transformed, make_transform, bounded), mp_start_method=MP_START
    )


def transformed_serial(transform, bounded: bool = False) -> TransformedEnv:
    return TransformedEnv(SerialEnv(2, functools.partial(bridge, bounded)), transform)


def transformed_parallel(transform, bounded: bool = False) -> TransformedEnv:
    base = ParallelEnv(2, functools.partial(bridge, bounded), mp_start_method=MP_START)
    return TransformedEnv(base, transform)


def paired_rollouts(transform, steps: int = 40, bounded: bool = False):
    """Rollouts of the raw and the transformed env with the same seed and the same actions."""
    raw_env, env = bridge(bounded), TransformedEnv(bridge(bounded), transform)
    torch.manual_seed(0)
    raw = raw_env.rollout(steps, break_when_any_done=False)
    torch.manual_seed(0)
    out = env.rollout(steps, break_when_any_done=False)
    assert torch.equal(raw["action"], out["action"])  # same actions, so the same transitions
    return raw, out


def transitions(rewards, terminated=None) -> TensorDict:
    """A batch of transitions as a replay buffer stores them."""
    r = torch.as_tensor(rewards, dtype=torch.float32).reshape(-1, 1)
    n = r.shape[0]
    term = (
        torch.zeros(n, 1, dtype=torch.bool)
        if terminated is None
        else torch.as_tensor(terminated, dtype=torch.bool).reshape(n, 1)
    )
    return TensorDict(
        {
            "observation": torch.arange(n, dtype=torch.float32).unsqueeze(-1),
            "action": torch.zeros(n, dtype=torch.long),
            "next": {
                "observation": torch.arange(1, n + 1, dtype=torch.float32).unsqueeze(-1),
                "reward": r,
                "terminated": term,
                "done": term.clone(),
            },
        },
        batch_size=[n],
    )
