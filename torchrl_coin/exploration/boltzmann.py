"""Boltzmann (softmax) exploration over Q-values, shaped like TorchRL's ``EGreedyModule``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_coin._typing import module_keys
from torchrl_coin.exploration._common import (
    check_finite,
    check_positive_int,
    resolve_action_spec,
    write_action,
)

__all__ = ["BoltzmannModule", "boltzmann_action"]


def boltzmann_action(
    action_value: torch.Tensor,
    temperature: float | torch.Tensor,
    *,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Samples ``a ~ softmax(Q(s, .) / temperature)``; returns int64 indices ``[*B]``.

    ``temperature`` is a positive scalar or a ``[*B]`` tensor. Sampling uses the
    Gumbel-max trick (one uniform per action), which is exactly a softmax sample.

    Examples:
        >>> import torch
        >>> g = torch.Generator().manual_seed(0)
        >>> q = torch.tensor([[0.0, 100.0]])
        >>> boltzmann_action(q, 1.0, generator=g)
        tensor([1])
    """
    t = torch.as_tensor(temperature, dtype=action_value.dtype, device=action_value.device)
    if t.ndim > 0:
        t = t.unsqueeze(-1)
    # Gumbel-max: argmax(Q / T + G), G ~ Gumbel(0, 1), is a sample of softmax(Q / T)
    u = torch.rand(action_value.shape, generator=generator, device=action_value.device)
    gumbel = -torch.log(-torch.log(u.clamp_min(1e-20)))
    return (action_value / t + gumbel).argmax(-1)


class BoltzmannModule(TensorDictModuleBase):
    """Boltzmann exploration: samples the action from ``softmax(Q(s, .) / T)``.

    Placed after a Q-value module (``QValueModule``, ``QValueActor``) in a
    ``TensorDictSequential``, as TorchRL's ``EGreedyModule`` is: it reads
    ``action_value_key`` and overwrites ``action_key``. It explores only when
    ``exploration_type()`` is ``RANDOM`` or unset; under ``DETERMINISTIC`` (or
    ``MODE``/``MEAN``) the greedy action written before it is left as it is.

    The temperature anneals linearly from ``temperature_init`` to
    ``temperature_end`` over ``annealing_num_steps`` frames; :meth:`step` is
    closed-form (``T = init + (end - init) * min(1, frames / annealing_num_steps)``),
    so ``step(10**6)`` costs the same as ``step(1)``. ``temperature``, the bounds and
    the frame count are buffers (in ``state_dict()``, moved by ``.to()``).

    Args:
        spec (TensorSpec, optional): the action spec (``Categorical`` or ``OneHot``,
            or a ``Composite`` holding it); the written action takes its format.
            ``None`` writes int64 indices.
        temperature_init (float, optional): initial temperature, > 0. Defaults to ``1.0``.
        temperature_end (float, optional): final temperature, > 0. Defaults to
            ``temperature_init`` (constant).
        annealing_num_steps (int, optional): frames to reach ``temperature_end``.
            Defaults to ``1000``.

    Keyword Args:
        action_key (NestedKey, optional): Defaults to ``"action"``.
        action_value_key (NestedKey, optional): Defaults to ``"action_value"``.
        generator (torch.Generator, optional): source of randomness (default: torch's
            global generator).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.data import Categorical
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> from torchrl.modules import QValueModule
        >>> from torchrl_coin.exploration import BoltzmannModule
        >>> from torchrl_coin.tabular import QTable
        >>> q = QTable(1, 3)
        >>> q.table[0] = torch.tensor([0.0, 1.0, 2.0])
        >>> spec = Categorical(3)
        >>> boltz = BoltzmannModule(spec, temperature_init=1.0, temperature_end=0.5,
        ...                         annealing_num_steps=100,
        ...                         generator=torch.Generator().manual_seed(0))
        >>> policy = TensorDictSequential(q, QValueModule(spec=spec), boltz)
        >>> td = policy(TensorDict({"state": torch.zeros(1000, dtype=torch.long)}, [1000]))
        >>> torch.bincount(td["action"], minlength=3) / 1000  # softmax([0, 1, 2]) = .09 .24 .67
        tensor([0.0850, 0.2630, 0.6520])
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     policy(TensorDict({"state": torch.zeros(4, dtype=torch.long)}, [4]))["action"]
        tensor([2, 2, 2, 2])
        >>> boltz.step(50); round(boltz.temperature.item(), 3)
        0.75
    """

    # buffers
    temperature_init: torch.Tensor
    temperature_end: torch.Tensor
    temperature: torch.Tensor
    frames: torch.Tensor

    def __init__(
        self,
        spec: TensorSpec | None = None,
        temperature_init: float = 1.0,
        temperature_end: float | None = None,
        annealing_num_steps: int = 1000,
        *,
        action_key: NestedKey = "action",
        action_value_key: NestedKey = "action_value",
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        t0 = check_finite("BoltzmannModule", "temperature_init", temperature_init, positive=True)
        t1 = (
            t0
            if temperature_end is None
            else check_finite("BoltzmannModule", "temperature_end", temperature_end, positive=True)
        )
        self.annealing_num_steps = check_positive_int(
            "BoltzmannModule", "annealing_num_steps", annealing_num_steps
        )
        self.action_key = action_key
        self.action_value_key = action_value_key
        self.in_keys = module_keys(action_value_key)
        self.out_keys = module_keys(action_key)
        self._spec = resolve_action_spec("BoltzmannModule", spec, action_key)
        self.generator = generator
        self.register_buffer("temperature_init", torch.tensor(t0))
        self.register_buffer("temperature_end", torch.tensor(t1))
        self.register_buffer("temperature", torch.tensor(t0))
        self.register_buffer("frames", torch.zeros((), dtype=torch.long))

    @property
    def spec(self) -> TensorSpec | None:
        return self._spec

    def step(self, frames: int = 1) -> None:
        """Advances the annealing by ``frames`` frames (closed form)."""
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 0:
            raise ValueError(
                f"BoltzmannModule.step: frames must be an integer >= 0, got {frames!r}."
            )
        self.frames.add_(frames)
        frac = min(1.0, float(self.frames) / self.annealing_num_steps)
        self.temperature.copy_(
            self.temperature_init + (self.temperature_end - self.temperature_init) * frac
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        q = tensordict.get(self.action_value_key, None)
        if q is None:
            raise KeyError(
                f"BoltzmannModule: key {self.action_value_key!r} not found; place the module "
                "after a Q-value module (QValueModule writes 'action_value')."
            )
        idx = boltzmann_action(q, self.temperature, generator=self.generator)
        tensordict.set(self.action_key, write_action(idx, self._spec, q.shape[-1]))
        return tensordict
