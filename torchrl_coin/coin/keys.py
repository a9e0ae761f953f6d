"""Where :class:`~torchrl_coin.DualCOIN` reads its signals: TorchRL's own keys by default."""

from __future__ import annotations

from dataclasses import dataclass, fields

from tensordict.utils import NestedKey

__all__ = ["COINKeys"]


@dataclass(frozen=True)
class COINKeys:
    """The tensordict keys the controller reads (TorchRL's defaults).

    Attributes:
        episode_reward: finished-episode returns, read where ``done`` is true
            (:class:`~torchrl.envs.RewardSum` writes ``("next", "episode_reward")``).
        done: episode ends, ``("next", "done")``.
        reward: per-step rewards, ``("next", "reward")``.
        terminated: terminal flags, ``("next", "terminated")`` (terminal modes read them).
        td_error: what the loss writes into a sampled batch (``DQNLoss``: the squared TD
            error at ``"td_error"``).
        action_value: what the value network writes (``QValueActor``: ``"action_value"``).

    Examples:
        >>> from torchrl_coin.coin import COINKeys
        >>> COINKeys(episode_reward=("next", "return")).episode_reward
        ('next', 'return')
        >>> COINKeys().next_subkeys()["done"]
        'done'
    """

    episode_reward: NestedKey = ("next", "episode_reward")
    done: NestedKey = ("next", "done")
    reward: NestedKey = ("next", "reward")
    terminated: NestedKey = ("next", "terminated")
    td_error: NestedKey = "td_error"
    action_value: NestedKey = "action_value"

    def next_subkeys(self) -> dict[str, str | None]:
        """For keys of the form ``("next", name)``: ``name`` (read from the ``"next"``
        sub-tensordict in one lookup); ``None`` for the others."""
        out: dict[str, str | None] = {}
        for f in fields(self):
            key = getattr(self, f.name)
            nested = isinstance(key, tuple) and len(key) == 2 and key[0] == "next"
            out[f.name] = key[1] if nested else None
        return out


#: what to do when a key is missing from a collected batch
KEY_HINTS: dict[str, str] = {
    "episode_reward": "append torchrl.envs.RewardSum() to the env's transforms "
    "(it writes 'episode_reward'), or pass keys=COINKeys(episode_reward=...)",
    "done": "pass keys=COINKeys(done=...)",
    "reward": "pass keys=COINKeys(reward=...)",
    "terminated": "pass keys=COINKeys(terminated=...)",
}
