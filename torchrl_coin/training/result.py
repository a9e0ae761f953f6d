"""What a DQN run returns: :class:`RunResult`."""

from __future__ import annotations

from dataclasses import dataclass, field

from torchrl_coin.training.config import DQNConfig

__all__ = ["RunResult"]


@dataclass
class RunResult:
    """What a run produced: episode returns with the env step at which each ended.

    Examples:
        >>> from torchrl_coin.training import DQNConfig, train_dqn
        >>> res = train_dqn(DQNConfig(total_steps=200, learning_starts=100, hidden=(8,)))
        >>> res.episode_steps[0] > 0, len(res.episode_returns) == len(res.episode_steps)
        (True, True)
        >>> res.last_mean(3) == sum(res.episode_returns[-3:]) / 3
        True
    """

    config: DQNConfig
    episode_steps: list[int]
    episode_returns: list[float]
    coin_history: list[tuple[int, float, float]]
    final_offset: float
    iterations: int
    wall_time: float
    eval_steps: list[int] = field(default_factory=list)
    """Env steps at which the greedy evaluations ran."""
    eval_returns: list[float] = field(default_factory=list)
    """Mean undiscounted return of each greedy evaluation."""
    resumed_at: int | None = None
    """Env step of the checkpoint this run resumed from (``None``: started fresh)."""
    resumed_exact: bool = True
    """``False`` if it resumed from a mid-episode checkpoint (see :func:`train_dqn`)."""
    eval_time: float = 0.0
    """Seconds of ``wall_time`` spent in greedy evaluations."""

    @property
    def steps_per_second(self) -> float:
        """Training env steps per second of this process (greedy evaluations not counted;
        a resumed run counts the steps after its checkpoint)."""
        steps = self.config.total_steps - (self.resumed_at or 0)
        return steps / max(self.wall_time - self.eval_time, 1e-9)

    def last_mean(self, n: int = 10) -> float:
        """Mean return of the last ``n`` episodes (``nan`` if none ended)."""
        tail = self.episode_returns[-n:]
        return sum(tail) / len(tail) if tail else float("nan")
