"""The DQN recipe: TorchRL parts with COIN or a baseline strategy (the CLI's ``train``).

:class:`DQNConfig` holds a run's settings, :func:`train_dqn` runs it; the strategies are
builders in :mod:`~torchrl_coin.training.strategies` (:func:`register_strategy` adds one).
"""

from torchrl_coin.training.config import LOSSES, DQNConfig, config_dict
from torchrl_coin.training.denormals import denormals_flushed, flush_denormals
from torchrl_coin.training.dqn import train_dqn
from torchrl_coin.training.envs import env_horizon, make_env, make_q_network
from torchrl_coin.training.result import RunResult
from torchrl_coin.training.strategies import STRATEGIES, StrategyParts, register_strategy
from torchrl_coin.training.target_update import PolyakUpdate

__all__ = [
    "LOSSES",
    "STRATEGIES",
    "DQNConfig",
    "PolyakUpdate",
    "RunResult",
    "StrategyParts",
    "config_dict",
    "denormals_flushed",
    "env_horizon",
    "flush_denormals",
    "make_env",
    "make_q_network",
    "register_strategy",
    "train_dqn",
]
