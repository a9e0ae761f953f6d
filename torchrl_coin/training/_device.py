"""The device a run learns on, from its config's ``device`` string."""

from __future__ import annotations

import torch

__all__ = ["resolve_device"]


def resolve_device(device: str) -> torch.device:
    """The ``torch.device`` of a config's ``device`` (``"auto"``: CUDA where available);
    a clear error for a string torch cannot read.

    Examples:
        >>> resolve_device("cpu"), resolve_device("cuda:1")
        (device(type='cpu'), device(type='cuda', index=1))
    """
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if isinstance(device, torch.device):
        return device
    try:
        return torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(
            f"DQNConfig: device must be a torch device such as 'cpu', 'cuda' or 'cuda:0' "
            f"(or 'auto'), got {device!r}."
        ) from None
