"""The shortcut losses of the recipe's fast path.

:class:`FastDQNLoss` is TorchRL's ``DQNLoss`` with a shortcut ``forward`` for an
MLP inside a ``QValueActor`` (one observation key, no action mask) with the TD(0)
estimator, including double DQN, n-step transitions (``steps_to_next_obs`` from
``MultiStepTransform``) and prioritized-replay weights. It computes exactly what
``DQNLoss.forward`` computes, with the same operations in the same order:

* ``pred = Q(s)`` with the online parameters (the very ``Parameter`` objects of
  ``value_network_params``), the taken action's value picked as ``DQNLoss`` does
  (one-hot product-sum or ``gather``);
* ``next = Q_target(s')`` with ``target_value_network_params``, the greedy value
  chosen by the ``QValueModule``'s own functions (so ties count as it counts them);
* with ``double_dqn``, the action at ``s'`` chosen by the online network (no
  gradient) and valued by the target network, as ``DQNLoss`` does;
* the TD(0) target ``r + gamma * (~terminated).int() * next`` with the value
  estimator's own ``gamma`` buffer (``gamma ** steps_to_next_obs`` for n-step
  transitions), ``distance_loss`` and ``_reduce_loss`` of TorchRL (with the
  batch's ``priority_weight`` when ``DQNLoss`` would use it);
* ``(pred - target) ** 2`` written at the priority key (``"td_error"``) of the
  input tensordict, as ``DQNLoss`` does for prioritized replay buffers.

What it skips is the bookkeeping around those operations: cloning the input
tensordict, swapping parameters into the module with ``to_module`` (twice),
``step_mdp`` and writing every intermediate into tensordicts. The target network
runs through a private copy of the MLP whose tensors *are* the loss's target
parameters (shared storage), so a target update (``PolyakUpdate``, ``SoftUpdate``,
``load_state_dict``) that writes them in place is seen at once.

Any other configuration (another estimator, reward averaging, ``delay_value=False``,
lazy layers, an action mask) falls back to ``DQNLoss.forward``.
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

from torchrl_coin._compat import default_action_value, parameter_to_buffer
from torchrl_coin.objectives.all_action import AllActionDQNLoss

__all__ = ["FastAllActionDQNLoss", "FastDQNLoss", "plain_qvalue_parts"]


def plain_qvalue_parts(net) -> tuple | None:
    """``(body, qvalue_module)`` of a plain ``QValueActor`` (MLP + QValueModule), else ``None``."""
    modules = list(getattr(net, "module", []))
    if len(modules) != 2:
        return None
    body, qmod = modules
    if type(body) is not TensorDictModule or type(qmod) is not QValueModule:
        return None
    if qmod.action_mask_key is not None or qmod.action_space not in ("one_hot", "categorical"):
        return None
    if len(body.in_keys) != 1 or list(body.out_keys) != [qmod.action_value_key]:
        return None
    if list(qmod.in_keys) != [qmod.action_value_key]:
        return None
    return body, qmod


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
        if not self.delay_value or type(est) is not TD0Estimator:
            return None
        if getattr(est, "average_rewards", False):
            return None
        parts = plain_qvalue_parts(net)
        if parts is None or self.action_space not in ("one_hot", "categorical"):
            return None
        body, qmod = parts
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
            if not parameter_to_buffer(owner, name[-1], tensor.data):
                return None
        if sum(1 for _ in target_mlp.parameters()) != 0:
            return None
        choose = qmod.action_func_mapping[qmod.action_space]
        chosen_value = qmod.action_value_func_mapping.get(
            qmod.action_space, default_action_value(qmod)
        )
        return body.module, target_mlp, body.in_keys[0], choose, chosen_value

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        parts = self._fast_parts
        keys = self.tensor_keys
        est = self._value_estimator
        if parts is None or est is None:
            return super().forward(tensordict)
        online, target, obs_key, choose, chosen_value = parts
        # online Q of the taken action (as DQNLoss.forward)
        obs = tensordict.get(obs_key)
        pred_val = online(obs)
        action = tensordict.get(keys.action)
        if self.action_space == "categorical":
            if action.ndim != pred_val.ndim:
                action = action.unsqueeze(-1)
            pred_val_index = torch.gather(pred_val, -1, index=action).squeeze(-1)
        else:
            pred_val_index = (pred_val * action.to(torch.float)).sum(-1)
        # the TD(0) target (as TD0Estimator.value_estimate); n-step transitions carry
        # steps_to_next_obs and bootstrap with gamma ** steps
        reward = tensordict.get(("next", keys.reward))
        if est.gamma.device != reward.device:
            est.gamma = est.gamma.to(reward.device)
        gamma = est.gamma
        steps = tensordict.get(est.tensor_keys.steps_to_next_obs, None)
        if steps is not None:
            gamma = gamma ** steps.view_as(reward)
        with torch.no_grad():
            next_obs = tensordict.get(("next", obs_key))
            next_values, extra = self._target_values(target, next_obs, obs)
            if self.double_dqn:  # the online network picks the action, the target values it
                next_action = choose(online(next_obs))
                if self.action_space == "categorical":
                    if next_action.ndim != next_values.ndim:
                        next_action = next_action.unsqueeze(-1)
                    next_value = torch.gather(next_values, -1, index=next_action)
                else:
                    next_value = (next_values * next_action).sum(-1, keepdim=True)
            else:
                next_value = chosen_value(next_values, choose(next_values))
            terminated = tensordict.get(("next", keys.terminated), None)
            if terminated is None:
                terminated = tensordict.get(("next", keys.done))
            if not (next_value.shape == reward.shape == terminated.shape):
                return super().forward(tensordict)
            target_value = (reward + gamma * (~terminated).int() * next_value).squeeze(-1)
            priority = (pred_val_index - target_value).pow(2).unsqueeze(-1)
        if tensordict.device is not None:
            priority = priority.to(tensordict.device)
        tensordict.set(keys.priority, priority, inplace=True)
        loss = distance_loss(pred_val_index, target_value, self.loss_function)
        loss = self._reduce_loss(loss, tensordict=tensordict, weights=self._weights(tensordict))
        return self._fast_output(loss, tensordict, pred_val, action, extra)

    def _weights(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        """Prioritized-replay importance weights, read as ``DQNLoss.forward`` reads them."""
        if (
            self.use_prioritized_weights in (True, "auto")
            and self.tensor_keys.priority_weight in tensordict.keys()  # noqa: SIM118 (TensorDict)
        ):
            return tensordict.get(self.tensor_keys.priority_weight)
        return None

    def _target_values(self, target, next_obs: torch.Tensor, obs: torch.Tensor) -> tuple:
        """``(Q_target(s'), extra)``: the target pass of the TD target (no gradient).

        ``extra`` is handed to :meth:`_fast_output`; subclasses that need more of the
        target network compute it here (called under ``torch.no_grad``).
        """
        return target(next_obs), None

    def _fast_output(self, loss, tensordict, pred_val, action, extra) -> TensorDict:
        """The output of the shortcut (subclasses add terms that reuse its tensors)."""
        return TensorDict(loss=loss)


class FastAllActionDQNLoss(FastDQNLoss, AllActionDQNLoss):
    """:class:`~torchrl_coin.objectives.AllActionDQNLoss` on the shortcut of :class:`FastDQNLoss`.

    Same results as ``AllActionDQNLoss`` (checked in ``tests/test_all_action_loss.py``);
    the shortcut reuses the online ``Q(s)`` of the taken-action term and adds one
    target-network pass on ``s`` (one call on ``s`` and ``s'`` stacked saves nothing
    measurable: ``benchmarks/update_pieces.py``). Falls back to
    ``AllActionDQNLoss.forward`` where ``FastDQNLoss`` falls back to ``DQNLoss.forward``.
    """

    def _target_values(self, target, next_obs: torch.Tensor, obs: torch.Tensor) -> tuple:
        return target(next_obs), target(obs)

    def _fast_output(self, loss, tensordict, pred_val, action, extra) -> TensorDict:
        q_target = extra
        other = self._reduce_loss(
            self._other_actions_per_sample(pred_val, q_target, action),
            tensordict=tensordict,
            weights=self._weights(tensordict),
        )
        return TensorDict(
            loss=loss + self.other_actions_weight * other, loss_other_actions=other.detach()
        )
