"""The reward offset's experimental terminal values: a learned absorbing value, and the
capped value charged every raise of the offset."""

from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from torchrl_coin.transforms._options import TERMINAL_MODES, init_signature
from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["AbsorbingRewardOffset"]


class AbsorbingRewardOffset(RewardOffset):
    r"""A :class:`~torchrl_coin.RewardOffset` with the experimental terminal values.

    Everything :class:`~torchrl_coin.RewardOffset` does, plus:

    * ``terminal="absorbing"``: ``V_T`` is the learned :attr:`absorbing_value`, trained on
      its own self-loop target ``-B + gamma * V_T`` with the target network's lag
      (:meth:`update_absorbing`; ``absorbing_clock`` says what advances it). It converges
      to the closed form but lags behind a raised offset as the other values do. Replay
      buffer only: :class:`~torchrl_coin.DualCOIN`'s ``observe_loss`` advances it.
    * ``iteration_charge=True`` (``terminal="capped"``): every raise of the offset past
      its start is charged to the absorbing state as the closed form charges it,
      ``V_T = -min(B / (1 - gamma), charge(B) + (B - B_s) / (1 - gamma))``, ``B_s`` the
      offset when :meth:`mark_charge_base` was first called (DualCOIN calls it when its
      iterations may begin).

    ``RewardOffset(...)`` called with ``absorbing_tau``, ``absorbing_clock`` or
    ``iteration_charge`` builds this class.

    Args:
        offset (float or torch.Tensor, optional): the starting offset ``B``. Defaults to ``0.0``.

    Keyword Args:
        terminal (str, optional): ``"capped"``, ``"closed-form"``, ``"plain"`` or
            ``"absorbing"``. Defaults to ``"capped"``.
        gamma (float, optional): discount factor of the loss; ``"absorbing"`` needs it at
            construction. Defaults to ``None``.
        absorbing_tau (float, optional): soft-update rate of the absorbing value's target,
            in ``(0, 1]``: use the target network's (TorchRL's ``SoftUpdate`` default,
            ``eps=0.995``, is ``tau = 0.005``). Defaults to ``0.005``.
        absorbing_clock (str, optional): what advances the learned absorbing value:
            ``"updates"`` (one step per learner update), ``"terminals"`` (one per terminal
            transition sampled) or ``"batches"`` (one per sampled batch with a terminal
            transition). Defaults to ``"updates"``.
        iteration_charge (bool, optional): ``terminal="capped"`` only (see above).
            Defaults to ``False``.
        cap, ending_floor, in_keys, out_keys, terminated_key, steps_key: as
            :class:`~torchrl_coin.RewardOffset`'s.

    Examples:
        >>> import torch
        >>> from torchrl_coin.experimental import AbsorbingRewardOffset
        >>> a = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=0.9, absorbing_tau=0.5)
        >>> a.update_absorbing(1)  # V <- V + tau * (-B - (1 - gamma) V) from V = 0
        >>> a.absorbing_value, a.shift(torch.ones(1), terminated=torch.tensor([True]))
        (tensor(-0.5000), tensor([-0.4500]))
        >>> a.update_absorbing(1000); round(float(a.absorbing_value), 4)  # -B / (1 - gamma)
        -10.0
    """

    terminal_modes = TERMINAL_MODES

    def __init__(
        self,
        offset: float | torch.Tensor = 0.0,
        *,
        terminal: str = "capped",
        gamma: float | None = None,
        absorbing_tau: float = 0.005,
        absorbing_clock: str = "updates",
        iteration_charge: bool = False,
        cap: str | None = None,
        ending_floor: bool | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
        terminated_key: NestedKey = "terminated",
        steps_key: NestedKey = "steps_to_next_obs",
    ) -> None:
        self._build(
            offset,
            terminal=terminal,
            gamma=gamma,
            cap=cap,
            ending_floor=ending_floor,
            in_keys=in_keys,
            out_keys=out_keys,
            terminated_key=terminated_key,
            steps_key=steps_key,
            absorbing_tau=absorbing_tau,
            absorbing_clock=absorbing_clock,
            iteration_charge=iteration_charge,
        )

    @torch.no_grad()
    def update_absorbing(self, num_updates: int = 1) -> None:
        r"""Advances the absorbing state's value by ``num_updates`` learner updates.

        The absorbing state loops on itself with reward ``-B``; its value is "trained"
        like a one-state network on the self-loop target ``-B + gamma * V`` and tracked
        by a soft target update of rate ``absorbing_tau``:
        ``V <- V + tau * (-B - (1 - gamma) V)``. ``k`` such updates have the closed form

        .. math::
            V_k = V^* + (V_0 - V^*) (1 - \tau (1 - \gamma))^k, \quad V^* = -B / (1 - \gamma),

        so the value converges to the closed-form ``-B / (1 - gamma)`` (Lemma 2 holds at
        convergence) but lags behind a raised offset as every bootstrapped value does.
        A no-op unless ``terminal="absorbing"``.
        """
        if self.terminal != "absorbing" or num_updates <= 0:
            return
        gamma = cast(float, self.gamma)  # set: the absorbing mode needs it
        target = -self.offset / (1.0 - gamma)
        decay = (1.0 - self.absorbing_tau * (1.0 - gamma)) ** int(num_updates)
        self.absorbing_value.copy_(target + (self.absorbing_value - target) * decay)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.terminal == "absorbing":
            raise ValueError(
                "RewardOffset(terminal='absorbing') learns its terminal value from the "
                "learner's updates, which an env step does not see: put it in the replay "
                "buffer (ReplayBuffer(transform=...)), or use terminal='closed-form' in an env."
            )
        return super()._call(next_tensordict)


AbsorbingRewardOffset.__signature__ = init_signature(AbsorbingRewardOffset)  # type: ignore[attr-defined]
