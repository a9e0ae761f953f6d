"""Where :class:`~torchrl_coin.coin._dual_signals.SignalTracker` reads the signals of a
collected batch directly: a plain ``TensorDict`` whose signals are all at ``("next",
name)`` (the default keys), read from its entries without the key parsing of ``get``; and the batches kept until a
fold, made one tensor per signal (:func:`flat_cat`)."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict

from torchrl_coin._compat import entries

__all__ = ["flat_cat", "is_host_frame", "plain_signals"]


def plain_signals(
    names: list[str] | None, batch: Any, reads_terminated: bool
) -> tuple[Any, ...] | None:
    """The signals of a plain ``TensorDict`` batch whose keys are all ``("next", name)``
    (``names``: the reward's, the done flag's, the episode return's and the terminal
    flag's, or ``None`` where a key is elsewhere), read directly: ``(next, reward, done,
    episode return, terminal flags or None)``; ``None`` where another case applies or a
    key is missing (the general reads say what is missing)."""
    if names is None or type(batch) is not TensorDict:
        return None
    nxt = entries(batch).get("next")
    if type(nxt) is not TensorDict:
        return None
    items = entries(nxt)
    reward, done, ep_reward = items.get(names[0]), items.get(names[1]), items.get(names[2])
    if reward is None or done is None or ep_reward is None:
        return None
    terminated = None
    if reads_terminated:
        terminated = items.get(names[3])
        if terminated is None:
            return None
    return nxt, reward, done, ep_reward, terminated


def is_host_frame(signals: tuple[Any, ...]) -> bool:
    """Whether :func:`plain_signals`' ``signals`` are one frame's on the CPU: ``[1, 1]``
    tensors there (what a collector of one frame per batch yields).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> one = torch.ones(1, 1)
        >>> frame = TensorDict(next=TensorDict(reward=one, done=one.bool(),
        ...                    episode_reward=one, batch_size=[1]), batch_size=[1])
        >>> names = ["reward", "done", "episode_reward", "terminated"]
        >>> is_host_frame(plain_signals(names, frame, False))
        True
        >>> plain_signals(names, frame, True) is None  # no terminal flag in it
        True
    """
    _, reward, done, ep_reward, terminated = signals
    tensor = torch.Tensor
    # each a [1, 1] tensor on the CPU (written out: this runs on every collected frame)
    return (
        type(reward) is tensor
        and type(done) is tensor
        and type(ep_reward) is tensor
        and reward.shape == _FRAME
        and done.shape == _FRAME
        and ep_reward.shape == _FRAME
        and reward.is_cpu
        and done.is_cpu
        and ep_reward.is_cpu
        and (
            terminated is None
            or (type(terminated) is tensor and terminated.shape == _FRAME and terminated.is_cpu)
        )
    )


#: the shape of one frame's signal in a batch of one frame per batch
_FRAME = (1, 1)


def flat_cat(tensors: list[Any]) -> torch.Tensor:
    """The tensors flattened and concatenated, in order (one copy): the signals of the
    batches pending until a fold, as one tensor each."""
    if len(tensors) == 1:
        return tensors[0].reshape(-1)
    if all(t.dim() == 2 for t in tensors) and len({t.shape[1] for t in tensors}) == 1:
        return torch.cat(tensors).reshape(-1)  # [frames, k] each: no reshape per batch
    return torch.cat([t.reshape(-1) for t in tensors])
