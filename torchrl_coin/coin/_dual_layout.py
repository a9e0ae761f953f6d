"""The layout of :meth:`DualCOIN.state_dict <torchrl_coin.DualCOIN.state_dict>` as
:meth:`~torchrl_coin.DualCOIN.load_state_dict` reads it: one entry per part, and the flat
layout of torchrl-coin 0.1.0 (counters, probe set and generator at the top level), which
still loads."""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["checked_offset", "nested_state"]


def checked_offset(offset: Any) -> torch.Tensor | None:
    """A checkpoint's offset as a 0-d float tensor (``None`` where it has none); a
    non-finite or non-scalar one raises, before any state changes."""
    if offset is None:
        return None
    offset = torch.as_tensor(offset, dtype=torch.float32)
    if offset.ndim != 0 or not torch.isfinite(offset):
        raise ValueError(
            f"DualCOIN.load_state_dict: 'offset' must be a finite scalar, got {offset!r}."
        )
    return offset


def nested_state(state_dict: dict[str, Any]) -> dict[str, Any]:
    """``state_dict`` with one entry per part (``"signals"``, ``"start"``, ``"meter"``,
    ``"values"``, ...): a nested one as it is; a flat one (0.1.0) with those entries
    read from its top level, and its probe set at ``"probe"``.

    Examples:
        >>> flat = {"frames": 7, "initialised": False, "next_check": 3, "probe": None}
        >>> state = nested_state(flat)
        >>> state["signals"]["frames"], state["start"], state["meter"]
        (7, {'ready': False}, {'next_check': 3})
    """
    if "signals" in state_dict:
        return state_dict
    return {
        **state_dict,
        "signals": state_dict,  # frames, episodes, updates
        "start": {"ready": state_dict.get("initialised", True)},
        "meter": {k: state_dict[k] for k in ("next_check", "optimism") if k in state_dict},
        "values": state_dict,  # the generator
    }
