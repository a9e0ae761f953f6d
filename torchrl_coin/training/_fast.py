"""Fast paths for the DQN loop: the same TorchRL parts with less per-call overhead.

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

:class:`LeafwiseTensorStorage` is ``LazyTensorStorage`` with a shortcut for the
two calls a replay buffer makes on every step: ``set`` of a contiguous run of
indices (what ``RoundRobinWriter.extend`` writes) copies each leaf into its slice
(measured 490 -> 30 us for one frame: the generic ``TensorDict.__setitem__`` with
a tensor index dominated), and ``get`` of a 1-d index tensor indexes the stored
tensordict directly instead of first slicing it to the filled length. The stored
values, the length, the last cursor and the mutation counter end up as with the
parent class; any other call (wrap-around, other keys or shapes, an int or
slice cursor, not yet initialised) goes to the parent.

:func:`lean_greedy_policy` is the acting side: the greedy action of a
``QValueActor`` (its ``QValueModule``'s own argmax function on the MLP's output),
as one ``TensorDictModule`` that writes only the action, for the collector.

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
from torchrl.data import LazyTensorStorage
from torchrl.modules.tensordict_module.actors import QValueModule
from torchrl.objectives import DQNLoss
from torchrl.objectives.utils import distance_loss
from torchrl.objectives.value import TD0Estimator

from torchrl_coin.objectives.all_action import AllActionDQNLoss

__all__ = [
    "FastAllActionDQNLoss",
    "FastDQNLoss",
    "LeafwiseTensorStorage",
    "lean_greedy_policy",
    "skip_private_key_filter",
]


def _plain_qvalue_parts(net) -> tuple | None:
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


class _GreedyAction(torch.nn.Module):
    def __init__(self, net: torch.nn.Module, choose) -> None:
        super().__init__()
        self.net = net
        self.choose = choose

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.choose(self.net(obs))


def lean_greedy_policy(qnet) -> TensorDictModule | None:
    """The greedy action of a plain ``QValueActor`` as one module (``None`` if not plain).

    Shares the actor's MLP (so it acts with the current weights) and uses the
    ``QValueModule``'s own action function, so the action is the actor's action;
    it only skips writing ``action_value`` and ``chosen_action_value``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl_coin.training._fast import lean_greedy_policy
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[8]),
        ...                     in_keys=["observation"], spec=OneHot(2))
        >>> td = TensorDict({"observation": torch.randn(5, 3)}, batch_size=[5])
        >>> lean = lean_greedy_policy(actor)
        >>> bool((lean(td.clone())["action"] == actor(td.clone())["action"]).all())
        True
    """
    parts = _plain_qvalue_parts(qnet)
    if parts is None:
        return None
    body, qmod = parts
    choose = qmod.action_func_mapping[qmod.action_space]
    return TensorDictModule(
        _GreedyAction(body.module, choose), in_keys=list(body.in_keys), out_keys=[qmod.out_keys[0]]
    )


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
        parts = _plain_qvalue_parts(net)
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


class LeafwiseTensorStorage(LazyTensorStorage):
    """``LazyTensorStorage`` whose per-step ``set`` and ``get`` skip generic indexing.

    Same constructor and same contents as ``LazyTensorStorage``; see the module
    docstring for what is short-cut and when it falls back.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import ReplayBuffer
        >>> from torchrl_coin.training._fast import LeafwiseTensorStorage
        >>> rb = ReplayBuffer(storage=LeafwiseTensorStorage(4))
        >>> for i in range(6):
        ...     _ = rb.extend(TensorDict({"x": torch.tensor([[float(i)]])}, batch_size=[1]))
        >>> rb.storage[torch.arange(4)]["x"].squeeze(-1), len(rb)
        (tensor([4., 5., 2., 3.]), 4)
    """

    _leaves: tuple | None = None
    _leaf_keys: tuple | None = None
    _node_sizes: tuple = ()
    _leaves_of: object = None

    def _leaf_pairs(self, data: TensorDictBase) -> tuple | None:
        """The stored leaves matching ``data``'s leaves, or ``None`` if the structure differs."""
        stored = self._storage
        if self._leaf_keys is None or self._leaves_of is not stored:
            self._leaves_of = stored  # re-read after a load_state_dict / re-init
            if not isinstance(stored, TensorDictBase) or stored.batch_dims != 1:
                return None
            keys = tuple(stored.keys(True, True))
            nodes = {k[:-1] for k in keys if isinstance(k, tuple)}
            self._leaf_keys = keys
            self._leaves = tuple(stored.get(k) for k in keys)
            # (node key, number of entries) for the root and every nested tensordict
            self._node_sizes = tuple(
                (node, len(stored.get(node).keys()) if node else len(stored.keys()))
                for node in sorted({(), *nodes})
            )
        # same structure: the same number of entries at every node (checked here)
        # and every stored key present (checked by ``get`` below)
        for node, size in self._node_sizes:
            sub = data.get(node, None) if node else data
            if sub is None or not isinstance(sub, TensorDictBase) or len(sub.keys()) != size:
                return None
        return self._leaves

    def set(self, cursor, data, *, set_cursor: bool = True):
        if (
            self.initialized
            and isinstance(cursor, torch.Tensor)
            and cursor.ndim == 1
            and cursor.numel() > 0
            and type(data) is TensorDict
            and data.batch_dims == 1
            and self._storage_keys is None
        ):
            n = cursor.numel()
            start = int(cursor[0])
            leaves = self._leaf_pairs(data)
            if (
                leaves is not None
                and int(cursor[-1]) == start + n - 1
                and data.batch_size[0] == n
                and start + n <= self.max_size
            ):
                srcs = [data.get(k, None) for k in self._leaf_keys]
                if all(
                    isinstance(s, torch.Tensor)
                    and s.shape[1:] == d.shape[1:]
                    and s.dtype == d.dtype
                    for s, d in zip(srcs, leaves)
                ):
                    if set_cursor:
                        self._set_last_cursor(cursor)
                        self._get_new_len(data, cursor)
                    for s, d in zip(srcs, leaves):
                        d[start : start + n].copy_(s)
                    self._bump_mutation_revision()
                    return
        return super().set(cursor, data, set_cursor=set_cursor)

    def get(self, index):
        stored = self._storage
        if (
            self.initialized
            and isinstance(index, torch.Tensor)
            and index.ndim == 1
            and index.dtype == torch.long
            and isinstance(stored, TensorDictBase)
        ):
            return stored[index]
        return super().get(index)


def skip_private_key_filter(collector, env) -> bool:
    """Turns off the collector's per-batch filter of private (``"_..."``) keys when the
    env declares none, so the filter would remove nothing; returns whether it did.

    The filter walks every key of every batch (about 0.1 ms a frame with
    ``frames_per_batch=1``). It is a private collector attribute, so this is guarded:
    if the attribute is gone in another TorchRL version, nothing changes.
    """
    if not hasattr(collector, "_exclude_private_keys"):
        return False
    keys = list(env.full_observation_spec.keys(True)) + list(env.full_action_spec.keys(True))
    keys += list(env.full_reward_spec.keys(True)) + list(env.full_done_spec.keys(True))
    keys += list(env.full_state_spec.keys(True))
    for key in keys:
        parts = (key,) if isinstance(key, str) else key
        if any(p.startswith("_") for p in parts):
            return False
    collector._exclude_private_keys = False
    return True
