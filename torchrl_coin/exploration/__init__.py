"""Exploration baselines that TorchRL lacks, shaped like TorchRL's ``EGreedyModule``.

* :class:`BoltzmannModule`: softmax over Q-values with an annealable temperature.
* :class:`UCBModule`: UCB1 with per-(state, action) counts (tabular).
* :class:`CountBonus`: count-based intrinsic reward, for "curious" epsilon-greedy.
* :func:`optimistic_q_table`: optimistic initialization of a Q-table.
* :func:`egreedy_action`, :func:`boltzmann_action`, :func:`ucb_action`: the tensor
  cores of the above (epsilon-greedy for users is TorchRL's ``EGreedyModule``).
"""

from torchrl_coin.exploration.boltzmann import BoltzmannModule, boltzmann_action
from torchrl_coin.exploration.count_bonus import CountBonus
from torchrl_coin.exploration.egreedy import egreedy_action
from torchrl_coin.exploration.optimistic import optimistic_q_table
from torchrl_coin.exploration.ucb import UCBModule, ucb_action

__all__ = [
    "BoltzmannModule",
    "CountBonus",
    "UCBModule",
    "boltzmann_action",
    "egreedy_action",
    "optimistic_q_table",
    "ucb_action",
]
