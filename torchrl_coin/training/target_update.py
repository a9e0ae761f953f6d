"""The recipe's soft target update: TorchRL's ``SoftUpdate`` in one fused call."""

from __future__ import annotations

import torch
from torchrl.objectives import LossModule, SoftUpdate

from torchrl_coin._compat import soft_update_keys

__all__ = ["PolyakUpdate"]


class PolyakUpdate(SoftUpdate):
    """``SoftUpdate(loss, tau=tau)`` whose ``step`` updates every target at once.

    ``target <- target + (1 - eps) * (source - target)`` (``eps = 1 - tau``, as
    ``SoftUpdate`` computes it) for all target parameters in one foreach ``lerp_``,
    instead of ``SoftUpdate.step``'s walk over the loss's parameter tensordicts (what
    that buys is measured in the throughput benchmark). Construction, ``init_``'s checks,
    ``state_dict`` and the check that no target is part of a graph are ``SoftUpdate``'s.
    The tensors are the loss's own: kept between steps, and read again from the loss
    whenever the loss holds other tensors than those (after a ``.to(device)`` that
    replaced them), so the update follows the loss wherever it goes. The result is the
    same as ``SoftUpdate``'s tensor for tensor.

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

    def __init__(self, loss_module: LossModule, *, tau: float) -> None:
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (0.0 < tau <= 1.0):
            raise ValueError(f"PolyakUpdate: tau must be a number in (0, 1], got {tau!r}.")
        super().__init__(loss_module, tau=tau)
        self._keys = soft_update_keys(self)
        self._pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def _loss_tensor(self, name: str, key: tuple[str, ...]) -> torch.Tensor:
        return getattr(self.loss_module, name).get(key)

    def _current_pairs(self) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """``(sources, targets)`` as the loss holds them now."""
        src_name, dst_name, key = self._keys[0]
        pairs = self._pairs
        if (
            pairs is None
            or pairs[0][0] is not self._loss_tensor(src_name, key)
            or pairs[1][0] is not self._loss_tensor(dst_name, key)
        ):
            pairs = self._pairs = (
                [self._loss_tensor(s, k) for s, _, k in self._keys],
                [self._loss_tensor(d, k) for _, d, k in self._keys],
            )
        return pairs

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(
                "PolyakUpdate must be initialized (PolyakUpdate.init_()) before calling step()"
            )
        src, dst = self._current_pairs()
        if any(t.requires_grad for t in dst):
            raise RuntimeError("PolyakUpdate: a target parameter is part of a graph.")
        with torch.no_grad():
            torch._foreach_lerp_(dst, src, 1 - self.eps)
