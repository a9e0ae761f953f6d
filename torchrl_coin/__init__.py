"""torchrl-coin: COIN (Continual Optimistic INitialization) exploration for TorchRL.

The public surface:

* :class:`RewardOffset`: a TorchRL ``Transform`` that subtracts the COIN offset from rewards,
  in an env pipeline or in a replay buffer (at sample time).
* :class:`DualCOIN`: the dual-COIN controller (a TorchRL trainer hook, also for hand-written
  loops); :class:`COINKeys` says where it reads, :class:`OffsetGuard` how large the offset
  may get.
* :class:`TabularCOIN`, :class:`QTable`, :func:`q_learning_update`: vanilla COIN for Q-tables.
* :mod:`torchrl_coin.coin`: the COIN iteration and its parts (triggers, bonus rules, targets).
* :mod:`torchrl_coin.envs`: the bridge-crossing MDP (:class:`~torchrl_coin.envs.BridgeEnv`).
* Exploration baselines: :class:`BoltzmannModule`, :class:`UCBModule`, :class:`CountBonus`,
  :func:`optimistic_q_table`, and :class:`OptimisticRewardNormalization` (the
  "Optimistic (norm.)" baseline's reward transform).
* :mod:`torchrl_coin.experimental`: options no recommended configuration uses.

Examples:
    >>> import torchrl_coin
    >>> from torchrl_coin import DualCOIN, RewardOffset
    >>> RewardOffset().terminal, "DualCOIN" in torchrl_coin.__all__
    ('capped', True)
"""

from torchrl_coin import coin, envs, experimental
from torchrl_coin._version import __version__
from torchrl_coin.coin import COINKeys, DualCOIN, OffsetGuard
from torchrl_coin.exploration import BoltzmannModule, CountBonus, UCBModule, optimistic_q_table
from torchrl_coin.tabular import QTable, TabularCOIN, q_learning_update
from torchrl_coin.transforms import OptimisticRewardNormalization, RewardOffset

__all__ = [
    "BoltzmannModule",
    "COINKeys",
    "CountBonus",
    "DualCOIN",
    "OffsetGuard",
    "OptimisticRewardNormalization",
    "QTable",
    "RewardOffset",
    "TabularCOIN",
    "UCBModule",
    "__version__",
    "coin",
    "envs",
    "experimental",
    "optimistic_q_table",
    "q_learning_update",
]
