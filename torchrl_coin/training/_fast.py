"""Fast paths for the DQN loop: the same TorchRL parts with less per-call overhead.

:class:`FastDQNLoss` is TorchRL's ``DQNLoss`` with a shortcut ``forward`` for the
plain case (one observation key, an MLP inside a ``QValueActor``, TD(0), no
double DQN, no action mask, no prioritized weights). It computes exactly what
``DQNLoss.forward`` computes, with the same operations in the same order:

* ``pred = Q(s)`` with the online parameters (the very ``Parameter`` objects of
  ``value_network_params``), the taken action's value picked as ``DQNLoss`` does
  (one-hot product-sum or ``gather``);
* ``next = Q_target(s')`` with ``target_value_network_params``, the greedy value
  chosen by the ``QValueModule``'s own functions (so ties count as it counts them);
* the TD(0) target ``r + gamma * (~terminated).int() * next`` with the value
  estimator's own ``gamma`` buffer, ``distance_loss`` and ``_reduce_loss`` of TorchRL;
* ``(pred - target) ** 2`` written at the priority key (``"td_error"``) of the
  input tensordict, as ``DQNLoss`` does for prioritized replay buffers.

What it skips is the bookkeeping around those operations: cloning the input
tensordict, swapping parameters into the module with ``to_module`` (twice),
``step_mdp`` and writing every intermediate into tensordicts. The target network
runs through a private copy of the MLP whose tensors *are* the loss's target
parameters (shared storage), so a target update (``PolyakUpdate``, ``SoftUpdate``,
``load_state_dict``) that writes them in place is seen at once.

Any other configuration, or an input that needs more (a ``steps_to_next_obs``
key, prioritized weights, reward averaging), falls back to ``DQNLoss.forward``.
``tests/test_training_fast.py`` checks that both give the same loss, gradients and
``td_error`` on the same batch.
"""

from __future__ import annotations

import copy

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.modules.tensordict_module.actors import QValueModule
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value import TD0Estimator

__all__ = ["FastDQNLoss"]


class FastDQNLoss(DQNLoss):
    """``DQNLoss`` with a shortcut forward for the plain MLP / TD(0) case (same results).

    Takes the arguments of :class:`~torchrl.objectives.DQNLoss`. The shortcut is
    used when :attr:`fast_path_available` is true (call :meth:`make_value_estimator`
    first, as with ``DQNLoss``); otherwise ``forward`` is ``DQNLoss.forward``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl_coin.training._fast import FastDQNLoss
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> spec = OneHot(2)
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"],
        ...                     spec=spec)
        >>> loss = FastDQNLoss(actor, action_space=spec, delay_value=True)
        >>> loss.make_value_estimator(gamma=0.9)
        >>> loss.fast_path_available
        True
        >>> batch = TensorDict({"observation": torch.randn(4, 3), "action": spec.rand((4,)),
        ...     "next": {"observation": torch.randn(4, 3), "reward": torch.ones(4, 1),
        ...              "done": torch.zeros(4, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(4, 1, dtype=torch.bool)}}, batch_size=[4])
        >>> out = loss(batch)
        >>> out["loss"].shape, batch["td_error"].shape
        (torch.Size([]), torch.Size([4, 1]))
    """

    _fast_parts: tuple | None = None

    def make_value_estimator(self, value_type=None, **hyperparams):
        out = super().make_value_estimator(value_type, **hyperparams)
        self._fast_parts = self._build_fast_parts()
        return out

    @property
    def fast_path_available(self) -> bool:
        """Whether ``forward`` takes the shortcut (for batches without extra keys)."""
        return self._fast_parts is not None

    def _build_fast_parts(self) -> tuple | None:
        net = self.value_network
        est = self._value_estimator
        if self.double_dqn or not self.delay_value or type(est) is not TD0Estimator:
            return None
        if getattr(est, "average_rewards", False):
            return None
        modules = list(getattr(net, "module", []))
        if len(modules) != 2:
            return None
        body, qmod = modules
        if type(body) is not TensorDictModule or type(qmod) is not QValueModule:
            return None
        if qmod.action_mask_key is not None or qmod.action_space not in ("one_hot", "categorical"):
            return None
        if self.action_space not in ("one_hot", "categorical"):
            return None
        if len(body.in_keys) != 1 or list(body.out_keys) != [qmod.action_value_key]:
            return None
        if list(qmod.in_keys) != [qmod.action_value_key]:
            return None
        keys = self.tensor_keys
        if keys.value != qmod.out_keys[2] or keys.action != qmod.out_keys[0]:
            return None
        if est.tensor_keys.reward != keys.reward or est.tensor_keys.done != keys.done:
            return None
        if any(torch.nn.parameter.is_lazy(p) for p in body.module.parameters()):
            return None  # lazy layers: shapes unknown until the first call
        # a private copy of the MLP whose tensors are the target parameters
        target_mlp = copy.deepcopy(body.module)
        target_params = self.target_value_network_params.get(("module", "0", "module"))
        for name, tensor in target_params.items(True, True):
            name = (name,) if isinstance(name, str) else name
            owner = target_mlp
            for part in name[:-1]:
                owner = getattr(owner, part)
            if name[-1] not in owner._parameters:
                return None
            del owner._parameters[name[-1]]
            owner.register_buffer(name[-1], tensor.data, persistent=False)
        if sum(1 for _ in target_mlp.parameters()) != 0:
            return None
        choose = qmod.action_func_mapping[qmod.action_space]
        chosen_value = qmod.action_value_func_mapping.get(
            qmod.action_space, qmod._default_action_value
        )
        return body.module, target_mlp, body.in_keys[0], choose, chosen_value

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        parts = self._fast_parts
        keys = self.tensor_keys
        if (
            parts is None
            or self._value_estimator is None
            or self._value_estimator.tensor_keys.steps_to_next_obs in tensordict.keys(True)
            or (
                self.use_prioritized_weights in (True, "auto")
                and tensordict.get(keys.priority_weight, None) is not None
            )
        ):
            return super().forward(tensordict)
        online, target, obs_key, choose, chosen_value = parts
        # online Q of the taken action (as DQNLoss.forward)
        pred_val = online(tensordict.get(obs_key))
        action = tensordict.get(keys.action)
        if self.action_space == "categorical":
            if action.ndim != pred_val.ndim:
                action = action.unsqueeze(-1)
            pred_val_index = torch.gather(pred_val, -1, index=action).squeeze(-1)
        else:
            pred_val_index = (pred_val * action.to(torch.float)).sum(-1)
        # TD(0) target with the target network (as TD0Estimator.value_estimate)
        reward = tensordict.get(("next", keys.reward))
        est = self._value_estimator
        if est.gamma.device != reward.device:
            est.gamma = est.gamma.to(reward.device)
        with torch.no_grad():
            next_values = target(tensordict.get(("next", obs_key)))
            next_value = chosen_value(next_values, choose(next_values))
            terminated = tensordict.get(("next", keys.terminated), None)
            if terminated is None:
                terminated = tensordict.get(("next", keys.done))
            if not (next_value.shape == reward.shape == terminated.shape):
                return super().forward(tensordict)
            target_value = (reward + est.gamma * (~terminated).int() * next_value).squeeze(-1)
            priority = (pred_val_index - target_value).pow(2).unsqueeze(-1)
        if tensordict.device is not None:
            priority = priority.to(tensordict.device)
        tensordict.set(keys.priority, priority, inplace=True)
        loss = distance_loss(pred_val_index, target_value, self.loss_function)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=None)
        return TensorDict(loss=loss)
