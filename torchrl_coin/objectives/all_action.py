"""``AllActionDQNLoss``: DQN with the actions not taken regressed to the target network.

TorchRL's :class:`~torchrl.objectives.DQNLoss` regresses the taken action's value
``Q(s, a)`` to the TD target ``y`` and leaves the other actions of ``s`` to
whatever the shared network does to them. The authors' dual-COIN code regresses
every action: the taken one to ``y``, each other action ``a'`` to the target
network's own value ``Q_target(s, a')`` (see ``shared/DESIGN.md``). Per sample::

    loss = d(Q(s, a), y) + w * sum_{a' != a} d(Q(s, a'), Q_target(s, a'))

with ``d`` the ``DQNLoss`` distance (``"l2"``: squared error) and ``w`` =
``other_actions_weight``. The taken-action term *is* ``DQNLoss``'s (same target,
same ``td_error`` priorities, same prioritized weights, same reduction); the
second term is reduced the same way and added. It anchors the values of actions
the greedy policy does not take to the slowly moving target network, so a
gradient step on the taken action does not drag them down with it through the
shared layers: their (optimistic) values survive until the actions are tried.

The reference averages the squared errors over the batch *and* the actions; the
sum over actions here keeps the taken-action term exactly ``DQNLoss``'s (the two
differ by a constant factor ``|A|`` in the loss scale, which Adam's step
normalisation largely removes).
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import distance_loss

from torchrl_coin._compat import reduce_loss

__all__ = ["AllActionDQNLoss", "other_actions_mask"]


def other_actions_mask(
    action: torch.Tensor, action_values: torch.Tensor, action_space: str
) -> torch.Tensor:
    """A float mask shaped like ``action_values``: 1 for the actions *not* taken.

    ``action`` is one-hot (``action_space="one_hot"``) or an index, with or without a
    trailing singleton dimension (``"categorical"``).

    Examples:
        >>> import torch
        >>> q = torch.zeros(2, 3)
        >>> other_actions_mask(torch.tensor([0, 2]), q, "categorical")
        tensor([[0., 1., 1.],
                [1., 1., 0.]])
        >>> other_actions_mask(torch.tensor([[0, 1]]), torch.zeros(1, 2), "one_hot")
        tensor([[1., 0.]])
    """
    if action_space == "categorical":
        index = action.long()
        if index.ndim != action_values.ndim:
            index = index.unsqueeze(-1)
        taken = torch.zeros_like(action_values, dtype=torch.float).scatter_(-1, index, 1.0)
    else:
        taken = action.to(torch.float)
    return 1.0 - taken


class AllActionDQNLoss(DQNLoss):
    """``DQNLoss`` plus a regression of the untaken actions to the target network's values.

    Args:
        value_network: as for :class:`~torchrl.objectives.DQNLoss`.
        other_actions_weight: ``w`` above (``0`` gives ``DQNLoss`` exactly). Default 1,
            the authors' loss; the package's dual-COIN default (``DQNConfig``, the CLI)
            is 0.3, chosen in ``benchmarks/coin_defaults.py``.
        **kwargs: the other ``DQNLoss`` keywords (``action_space``, ``double_dqn``,
            ``loss_function``, ``reduction``, ...). ``delay_value`` must stay ``True``:
            the untaken actions are regressed to the *target* network.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl_coin.objectives import AllActionDQNLoss
        >>> _ = torch.manual_seed(0)
        >>> spec = OneHot(2)
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[8]),
        ...                     in_keys=["observation"], spec=spec)
        >>> loss = AllActionDQNLoss(actor, action_space=spec)
        >>> loss.make_value_estimator(gamma=0.9)
        >>> batch = TensorDict({"observation": torch.randn(4, 3), "action": spec.rand((4,)),
        ...     "next": {"observation": torch.randn(4, 3), "reward": torch.ones(4, 1),
        ...              "done": torch.zeros(4, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(4, 1, dtype=torch.bool)}}, batch_size=[4])
        >>> out = loss(batch)
        >>> sorted(out.keys()), out["loss"].shape
        (['loss', 'loss_other_actions'], torch.Size([]))
    """

    def __init__(
        self,
        value_network: nn.Module,
        *,
        other_actions_weight: float = 1.0,
        **kwargs,
    ) -> None:
        if not kwargs.get("delay_value", True):
            raise ValueError(
                "AllActionDQNLoss: delay_value=False leaves no target network to regress "
                "the untaken actions to; keep delay_value=True (the default)."
            )
        w = other_actions_weight
        if not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
            raise ValueError(
                f"AllActionDQNLoss: other_actions_weight must be a finite number >= 0, got {w!r}."
            )
        super().__init__(value_network, **kwargs)
        self.other_actions_weight = float(w)

    def _prioritized_weights(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        if self.use_prioritized_weights in (True, "auto"):
            return tensordict.get(self.tensor_keys.priority_weight, None)
        return None

    def _other_actions_per_sample(
        self, q: torch.Tensor, q_target: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        mask = other_actions_mask(action, q, self.action_space)
        return (distance_loss(q, q_target, self.loss_function) * mask).sum(-1)

    def anchor_params(self) -> TensorDictBase:
        """The parameters whose values hold the untaken actions: the target network's."""
        return self.target_value_network_params

    def other_actions_loss(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The reduced second term (before the weight) for a sampled batch."""
        keys = self.tensor_keys
        obs = tensordict.select(*self.value_network_in_keys)
        online = obs.clone(False)
        with self.value_network_params.to_module(self.value_network, preserve_module_state=False):
            self.value_network(online)
        anchor = obs.clone(False)
        with (
            torch.no_grad(),
            self.anchor_params().to_module(self.value_network, preserve_module_state=False),
        ):
            self.value_network(anchor)
        per_sample = self._other_actions_per_sample(
            online.get(keys.action_value),
            anchor.get(keys.action_value),
            tensordict.get(keys.action),
        )
        return reduce_loss(self, per_sample, tensordict, self._prioritized_weights(tensordict))

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = super().forward(tensordict)
        other = self.other_actions_loss(tensordict)
        out.set("loss", out.get("loss") + self.other_actions_weight * other)
        out.set("loss_other_actions", other.detach())
        return out
