"""``SnapshotAnchorDQNLoss``: the untaken actions held at a snapshot of Q taken at a COIN iteration.

A COIN iteration makes the actions the greedy policy has not been taking look better
than the ones it has. With a Q-table that lasts until each action is tried; with a
network, every gradient step on a taken action moves the untaken ones through the
shared layers. :class:`~torchrl_coin.objectives.AllActionDQNLoss` holds the untaken
actions at the target network, which follows the online network within a few hundred
updates. This loss holds them at a *snapshot* of the network taken at each COIN
iteration instead, the network analogue of a Q-table whose untried entries keep the
values they had when optimism was restored. Per sample::

    loss = d(Q(s, a), y) + w * sum_{a' != a} d(Q(s, a'), Q_snap(s, a'))

The snapshot is released towards the online network by ``release`` per update
(``Q_snap <- Q_snap + release * (Q - Q_snap)``, on forward calls with gradients
enabled, so that a measurement under ``no_grad`` leaves it as it is): ``0`` keeps it frozen until the next
iteration, so an action tried after the iteration is held at its old value by every
transition in which it was not taken; a small ``release`` lets tried actions settle.
Before the first snapshot (:meth:`take_snapshot`) the untaken actions are held at the
target network, as :class:`~torchrl_coin.objectives.AllActionDQNLoss` holds them.

With :class:`~torchrl_coin.DualCOIN`, take a snapshot at each iteration::

    coin.register_iteration_hook(lambda bonus: loss.take_snapshot())

or take it and move every value to the iteration's new fixed point at once (Lemma 2,
:func:`shift_values`), so that only the untaken actions stay where they were::

    coin.register_iteration_hook(loss.shift_at_iteration)
"""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictParams
from torch import nn
from torchrl.objectives.utils import distance_loss

from torchrl_coin.objectives.all_action import AllActionDQNLoss, other_actions_mask

__all__ = ["SnapshotAnchorDQNLoss", "output_bias_key", "shift_values"]


def loss_gamma(loss_module: Any) -> float:
    """The discount of the loss's value estimator (``make_value_estimator`` must have run)."""
    from torchrl_coin.coin._checks import loss_discount

    gamma = loss_discount(loss_module)
    if gamma is None:
        raise ValueError(
            "SnapshotAnchorDQNLoss: the loss has no value estimator with a gamma; call "
            "loss.make_value_estimator(gamma=...) first."
        )
    return gamma


def output_bias_key(loss_module: Any) -> tuple[str, ...]:
    """The key, in the loss's parameter tensordicts, of the value network's output bias
    (the bias of its last ``nn.Linear``); raises a ``ValueError`` if it has none."""
    net = getattr(loss_module, "value_network", None)
    modules = dict(net.named_modules()) if isinstance(net, nn.Module) else {}
    linears = [n for n, m in modules.items() if isinstance(m, nn.Linear)]
    if not linears or getattr(modules[linears[-1]], "bias", None) is None:
        raise ValueError(
            "shift_values: the value network has no output nn.Linear with a bias to shift "
            "(build the Q-network with an MLP or a Linear output layer with bias=True)."
        )
    return (*linears[-1].split("."), "bias")


@torch.no_grad()
def shift_values(loss_module: Any, delta: float) -> None:
    """Adds ``delta`` to every action value of the online and the target network at once,
    through the output layer's bias.

    A COIN iteration that raises the reward offset by ``b`` moves every converged value by
    ``-b / (1 - gamma)`` (Lemma 2, with the closed-form terminal value). A network reaches
    that fixed point only through bootstrapped backups, slowest on states that loop,
    fastest on endings, and the difference makes loops look better than endings while it
    lasts. Shifting the outputs by ``delta = -b / (1 - gamma)`` puts every value there at
    once; with :class:`SnapshotAnchorDQNLoss`, whose snapshot is taken just before the
    shift, the untaken actions are then held ``b / (1 - gamma)`` above it: optimistic,
    as a Q-table after vanilla COIN's ``Q <- Q + b`` once the visited entries are corrected.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[4]),
        ...                     in_keys=["observation"], spec=OneHot(2))
        >>> loss = DQNLoss(actor, action_space="one-hot", delay_value=True)
        >>> obs = TensorDict({"observation": torch.randn(5, 3)}, [5])
        >>> before = actor(obs.clone())["action_value"]
        >>> shift_values(loss, -10.0)
        >>> torch.allclose(actor(obs.clone())["action_value"], before - 10.0)
        True
    """
    key = output_bias_key(loss_module)
    for name in ("value_network_params", "target_value_network_params"):
        params = getattr(loss_module, name, None)
        if params is not None:
            params.get(key).data.add_(float(delta))


class SnapshotAnchorDQNLoss(AllActionDQNLoss):
    """``DQNLoss`` plus a regression of the untaken actions to a snapshot of the network.

    Args:
        value_network: as for :class:`~torchrl.objectives.DQNLoss` (initialised: the
            snapshot copies its parameters).

    Keyword Args:
        other_actions_weight (float, optional): ``w`` above. Defaults to ``1.0``.
        release (float, optional): the snapshot's soft update towards the online
            network per forward call, in ``[0, 1]``. Defaults to ``0.0`` (frozen).
        free_greedy (bool, optional): the action that is greedy now at a sampled state is
            not held (only the other untaken ones are), so an action that became greedy
            through its optimism is learned from its own transitions. Defaults to ``False``.
        **kwargs: the other ``DQNLoss`` keywords.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl_coin.objectives import SnapshotAnchorDQNLoss
        >>> _ = torch.manual_seed(0)
        >>> spec = OneHot(2)
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[8]),
        ...                     in_keys=["observation"], spec=spec)
        >>> loss = SnapshotAnchorDQNLoss(actor, action_space=spec)
        >>> loss.make_value_estimator(gamma=0.9)
        >>> loss.has_snapshot
        False
        >>> loss.take_snapshot(); loss.has_snapshot
        True
        >>> batch = TensorDict({"observation": torch.randn(4, 3), "action": spec.rand((4,)),
        ...     "next": {"observation": torch.randn(4, 3), "reward": torch.ones(4, 1),
        ...              "done": torch.zeros(4, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(4, 1, dtype=torch.bool)}}, batch_size=[4])
        >>> float(loss(batch)["loss_other_actions"])  # the snapshot is the network: 0
        0.0
    """

    def __init__(
        self,
        value_network: nn.Module,
        *,
        other_actions_weight: float = 1.0,
        release: float = 0.0,
        free_greedy: bool = False,
        **kwargs: Any,
    ) -> None:
        r = release
        if isinstance(r, bool) or not (isinstance(r, (int, float)) and math.isfinite(r)):
            raise ValueError(
                f"SnapshotAnchorDQNLoss: release must be a number in [0, 1], got {release!r}."
            )
        if not 0.0 <= r <= 1.0:
            raise ValueError(f"SnapshotAnchorDQNLoss: release must be in [0, 1], got {release!r}.")
        super().__init__(value_network, other_actions_weight=other_actions_weight, **kwargs)
        self.release = float(r)
        if not isinstance(free_greedy, bool):
            raise ValueError(
                f"SnapshotAnchorDQNLoss: free_greedy must be a bool, got {free_greedy!r}."
            )
        self.free_greedy = free_greedy
        if any(torch.nn.parameter.is_lazy(p) for p in self.value_network_params.values(True, True)):
            raise ValueError(
                "SnapshotAnchorDQNLoss: the value network has uninitialised (lazy) layers; "
                "run it once on an input (e.g. qnet(env.reset())) before building the loss."
            )
        self.snapshot_params = TensorDictParams(
            self.value_network_params.data.clone(), no_convert=True
        )
        self._has_snapshot = False

    @property
    def has_snapshot(self) -> bool:
        """Whether a snapshot was taken (before one, the target network anchors)."""
        return self._has_snapshot

    def shift_at_iteration(self, bonus: float) -> None:
        """The snapshot, then the values shifted at once by ``-bonus / (1 - gamma)``
        (:func:`shift_values`): a hook for :meth:`~torchrl_coin.DualCOIN.register_iteration_hook`
        with ``RewardOffset(terminal="closed-form")``, whose converged values move by
        exactly that much."""
        gamma = loss_gamma(self)
        self.take_snapshot()
        shift_values(self, -float(bonus) / (1.0 - gamma))

    @torch.no_grad()
    def take_snapshot(self) -> None:
        """Copies the online network's parameters into the snapshot."""
        self.snapshot_params.data.update_(self.value_network_params.data)
        self._has_snapshot = True

    def anchor_params(self) -> TensorDictBase:
        """The snapshot's parameters once one was taken, the target network's before."""
        return self.snapshot_params if self._has_snapshot else self.target_value_network_params

    def _other_actions_per_sample(
        self, q: torch.Tensor, q_anchor: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        if self.free_greedy:
            # the action the greedy policy takes now is learned, not held: once an optimistic
            # action becomes greedy it is tried and corrected as a Q-table entry would be
            mask = other_actions_mask(action, q, self.action_space)
            greedy = torch.zeros_like(mask).scatter_(-1, q.detach().argmax(-1, keepdim=True), 1.0)
            per_sample = (
                distance_loss(q, q_anchor, self.loss_function) * mask * (1.0 - greedy)
            ).sum(-1)
        else:
            per_sample = super()._other_actions_per_sample(q, q_anchor, action)
        if self._has_snapshot and self.release > 0 and torch.is_grad_enabled():
            with torch.no_grad():  # training steps only
                self.snapshot_params.data.lerp_(self.value_network_params.data, self.release)
        return per_sample

    def get_extra_state(self) -> dict[str, Any]:
        return {"has_snapshot": self._has_snapshot}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self._has_snapshot = bool(state.get("has_snapshot", False))
