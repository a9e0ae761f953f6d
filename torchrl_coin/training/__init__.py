"""Training loops built from TorchRL parts (used by the command line and the benchmarks)."""

from torchrl_coin.training.denormals import denormals_flushed, flush_denormals
from torchrl_coin.training.dqn import (
    LOSSES,
    STRATEGIES,
    DQNConfig,
    PolyakUpdate,
    RunResult,
    config_dict,
    env_horizon,
    make_env,
    make_q_network,
    train_dqn,
)

__all__ = [
    "LOSSES",
    "STRATEGIES",
    "DQNConfig",
    "PolyakUpdate",
    "RunResult",
    "config_dict",
    "denormals_flushed",
    "env_horizon",
    "flush_denormals",
    "make_env",
    "make_q_network",
    "train_dqn",
]
