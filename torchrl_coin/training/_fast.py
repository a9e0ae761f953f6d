"""Fast paths for the DQN loop: the same TorchRL parts with less per-call overhead.

The learner is TorchRL's own (``DQNLoss``, a ``SoftUpdate``, ``torch.optim.Adam``); this
module has the acting module and the loop's options; the replay buffer's storage, writes and
samples are in :mod:`torchrl_coin.training._fast_buffer` (its names are importable from here
too).

:func:`lean_greedy_policy` is the acting side: the greedy action of a
``QValueActor`` (its ``QValueModule``'s own argmax function on the MLP's output),
as one ``TensorDictModule`` that writes only the action, for the collector.
"""

from __future__ import annotations

import contextlib
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torchrl.modules.tensordict_module.actors import QValueModule

from torchrl_coin._compat import disable_private_key_filter
from torchrl_coin.training._fast_buffer import (
    DirectSampleReplayBuffer,
    LeafwiseTensorStorage,
    ObservingCompose,
)

__all__ = [
    "FAST_COLLECTOR_KWARGS",
    "DirectSampleReplayBuffer",
    "LeafwiseTensorStorage",
    "ObservingCompose",
    "adam_kwargs",
    "import_pandas_once",
    "lean_greedy_policy",
    "plain_qvalue_parts",
    "skip_private_key_filter",
]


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
    parts = plain_qvalue_parts(qnet)
    if parts is None:
        return None
    body, qmod = parts
    choose = qmod.action_func_mapping[qmod.action_space]
    return TensorDictModule(
        _GreedyAction(body.module, choose), in_keys=list(body.in_keys), out_keys=[qmod.out_keys[0]]
    )


def skip_private_key_filter(collector, env) -> bool:
    """Turns off the collector's per-batch filter of private (``"_..."``) keys when the
    env declares none, so the filter would remove nothing; returns whether it did.

    The filter walks every key of every batch, a cost paid on every frame with
    ``frames_per_batch=1``. It is a private collector attribute, so this is guarded:
    if the attribute is gone in another TorchRL version, nothing changes.
    """
    keys = list(env.full_observation_spec.keys(True)) + list(env.full_action_spec.keys(True))
    keys += list(env.full_reward_spec.keys(True)) + list(env.full_done_spec.keys(True))
    keys += list(env.full_state_spec.keys(True))
    for key in keys:
        parts = (key,) if isinstance(key, str) else key
        if any(p.startswith("_") for p in parts):
            return False
    return disable_private_key_filter(collector)


#: collector options of the fast path: the loop consumes each batch (``coin.observe``,
#: ``rb.extend``) before the next one, so the collector may hand out its own buffer
#: (``return_same_td``) and skip the trajectory ids nobody reads.
FAST_COLLECTOR_KWARGS: dict[str, Any] = {
    "return_same_td": True,
    "track_traj_ids": False,
    "trust_policy": True,
}


def adam_kwargs(fast: bool) -> dict[str, Any]:
    """``fused=True`` on the fast path (one kernel for all parameters)."""
    return {"fused": True} if fast else {}


_PANDAS_TRIED = False


def import_pandas_once() -> None:
    """Imports pandas if installed: ``TensorDict.from_any`` (run on every output of a
    ``TensorDictModule``) calls ``importlib.util.find_spec("pandas")``, which is
    much cheaper once the module is in ``sys.modules``."""
    global _PANDAS_TRIED
    if not _PANDAS_TRIED:
        _PANDAS_TRIED = True
        with contextlib.suppress(ImportError):
            import pandas  # noqa: F401
