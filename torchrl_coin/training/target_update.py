"""The recipe's soft target update: TorchRL's ``SoftUpdate`` in one fused call."""

from __future__ import annotations

import torch
from torchrl.objectives import DQNLoss, SoftUpdate

__all__ = ["PolyakUpdate"]


class PolyakUpdate(SoftUpdate):
    """``SoftUpdate(loss, tau=tau)`` whose ``step`` updates every target at once.

    ``target <- target + tau * (source - target)`` for all target parameters in one
    ``torch._foreach_lerp_`` call, instead of ``SoftUpdate.step``'s loop over the
    tensordict leaves (0.28 ms -> 0.015 ms per update for a 2x256 MLP on 2 CPU cores,
    ``benchmarks/update_pieces.py``). Construction, checks and ``state_dict`` are
    ``SoftUpdate``'s. The result is the same tensor for tensor: the lerp weight is
    rounded to the parameters' float32 either way (checked bit for bit on 6,000-step
    CartPole runs, and in ``tests/test_training_fast.py``).

    Examples:
        >>> import torch
        >>> from torchrl.data import OneHot
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl_coin.training import PolyakUpdate
        >>> actor = QValueActor(MLP(in_features=3, out_features=2, num_cells=[4]),
        ...                     in_keys=["observation"], spec=OneHot(2))
        >>> loss = DQNLoss(actor, action_space="one-hot", delay_value=True)
        >>> update = PolyakUpdate(loss, tau=0.5)  # the targets start as copies
        >>> with torch.no_grad():  # a learning step moves the online parameters by 1
        ...     for p in loss.value_network_params.values(True, True):
        ...         _ = p.add_(1.0)
        >>> update.step()  # the targets move half way
        >>> src = loss.value_network_params["module", "0", "module", "0", "bias"]
        >>> dst = loss.target_value_network_params["module", "0", "module", "0", "bias"]
        >>> torch.allclose(src - dst, torch.full_like(src, 0.5))
        True
    """

    def __init__(self, loss_module: DQNLoss, *, tau: float) -> None:
        if not (0.0 < tau <= 1.0):
            raise ValueError(f"PolyakUpdate: tau must be in (0, 1], got {tau!r}.")
        super().__init__(loss_module, tau=tau)
        self.tau = float(tau)
        self._pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def _collect_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        src, dst = [], []
        for key in self._sources.keys(True, True):
            key = (key,) if isinstance(key, str) else key
            src.append(self._sources.get(key).data)
            dst.append(self._targets.get(("target_" + key[0], *key[1:])).data)
        return src, dst

    def step(self) -> None:
        if self._pairs is None:
            self._pairs = self._collect_pairs()
        src, dst = self._pairs
        torch._foreach_lerp_(dst, src, self.tau)
