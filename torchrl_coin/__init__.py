"""torchrl-coin: COIN (Continual Optimistic INitialization) exploration for TorchRL.

The public surface:

* :class:`RewardOffset`: a TorchRL ``Transform`` that subtracts the COIN offset from rewards,
  in an env pipeline or in a replay buffer (at sample time).
* :class:`DualCOIN`: the dual-COIN controller (a TorchRL trainer hook, also for hand-written loops).
* :class:`TabularCOIN`, :class:`QTable`: vanilla COIN for Q-tables.
* :mod:`torchrl_coin.coin`: the COIN iteration and its parts (triggers, bonus rules, targets).
* :mod:`torchrl_coin.envs`: the bridge-crossing MDP (:class:`~torchrl_coin.envs.BridgeEnv`).
* :mod:`torchrl_coin.exploration`: Boltzmann, UCB1, count bonus, optimistic initialisation.
* :class:`OptimisticRewardNormalization`: the "Optimistic (norm.)" baseline's reward transform.
* :func:`torchrl_coin.replay.prioritized_sampler`: TorchRL's prioritized sampler, with a
  pure-torch fallback where its C++ extension does not load.
"""

from torchrl_coin import envs
from torchrl_coin._version import __version__
from torchrl_coin.coin import (
    AllOf,
    AnyOf,
    ConvergedTrigger,
    DispersionTrigger,
    DualCOIN,
    OneShotTrigger,
    ScheduleTrigger,
    TDErrorTrigger,
)
from torchrl_coin.exploration import BoltzmannModule, CountBonus, UCBModule, optimistic_q_table
from torchrl_coin.tabular import QTable, TabularCOIN, q_learning_update
from torchrl_coin.transforms import OptimisticRewardNormalization, RewardOffset

__all__ = [
    "AllOf",
    "AnyOf",
    "BoltzmannModule",
    "ConvergedTrigger",
    "CountBonus",
    "DispersionTrigger",
    "DualCOIN",
    "OneShotTrigger",
    "OptimisticRewardNormalization",
    "QTable",
    "RewardOffset",
    "ScheduleTrigger",
    "TDErrorTrigger",
    "TabularCOIN",
    "UCBModule",
    "__version__",
    "envs",
    "optimistic_q_table",
    "q_learning_update",
]
