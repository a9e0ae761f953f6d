"""Tabular Q-learning: a batched Q-table module, the Q-learning update, vanilla COIN."""

from torchrl_coin.tabular.coin import TabularCOIN
from torchrl_coin.tabular.qlearning import q_learning_update
from torchrl_coin.tabular.qtable import QTable

__all__ = ["QTable", "TabularCOIN", "q_learning_update"]
