"""The one place where TorchRL internals are read or written.

Everything here touches a name TorchRL does not document as public. Each function is
small and guarded by ``tests/test_compat.py``, which fails with a message naming the
internal when a TorchRL release renames or removes it. Nothing else in the package
reads an underscored TorchRL attribute.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.trainers import TrainerHookBase

__all__ = [
    "TrainerHookBase",
    "built_value_estimator",
    "default_action_value",
    "disable_private_key_filter",
    "multistep_window",
    "parameter_to_buffer",
    "set_multistep_window",
    "set_writer_cursor",
    "writer_cursor",
]


def built_value_estimator(loss_module) -> Any:
    """The value estimator a TorchRL loss has built (``make_value_estimator``, or its first
    forward pass), or ``None``; unlike the public ``value_estimator`` property, reading it
    never builds a default one."""
    return getattr(loss_module, "_value_estimator", None)


def writer_cursor(replay_buffer) -> int:
    """The next write position of a replay buffer's round-robin writer.

    Read through the writer's public ``state_dict()``, whose ``"_cursor"`` entry is
    TorchRL's own name for it.
    """
    return int(replay_buffer.writer.state_dict().get("_cursor", 0))


def set_writer_cursor(replay_buffer, cursor: int) -> None:
    """Sets the writer's next write position (through its public ``load_state_dict``)."""
    replay_buffer.writer.load_state_dict({"_cursor": int(cursor)})


def multistep_window(transform) -> TensorDictBase | None:
    """The last ``n - 1`` steps a ``MultiStepTransform`` keeps between two ``extend`` calls
    (``None`` before the first one, or after :func:`set_multistep_window` with ``None``)."""
    return transform._buffer


def set_multistep_window(transform, window: TensorDictBase | None) -> None:
    """Replaces the window of :func:`multistep_window` (``None``: start a new trajectory)."""
    transform._buffer = window


def disable_private_key_filter(collector) -> bool:
    """Turns off the collector's per-batch removal of ``"_..."`` keys; returns whether the
    collector had that switch (``False``: nothing changed)."""
    if not hasattr(collector, "_exclude_private_keys"):
        return False
    collector._exclude_private_keys = False
    return True


def parameter_to_buffer(owner: torch.nn.Module, name: str, tensor: torch.Tensor) -> bool:
    """Replaces the parameter ``name`` of ``owner`` (not its children) by a non-persistent
    buffer holding ``tensor``; ``False`` (nothing changed) if ``owner`` has no such parameter.

    ``torch.nn.Module`` keeps its own parameters in ``_parameters``; torch offers no public
    call that removes one.
    """
    if name not in owner._parameters:
        return False
    del owner._parameters[name]
    owner.register_buffer(name, tensor, persistent=False)
    return True


def default_action_value(qvalue_module) -> Any:
    """The function a ``QValueModule`` uses to pick the chosen action's value when its
    action space has no entry of its own in ``action_value_func_mapping``."""
    return qvalue_module._default_action_value
