"""Environments: the bridge-crossing MDP of the COIN paper (Figure 1)."""

from torchrl_coin.envs.bridge import (
    ACTION_NAMES,
    DOWN,
    LEFT,
    NUM_ACTIONS,
    RIGHT,
    UP,
    BridgeEnv,
)
from torchrl_coin.envs.switching import StepSwitchBridgeEnv

__all__ = [
    "ACTION_NAMES",
    "DOWN",
    "LEFT",
    "NUM_ACTIONS",
    "RIGHT",
    "UP",
    "BridgeEnv",
    "StepSwitchBridgeEnv",
]
