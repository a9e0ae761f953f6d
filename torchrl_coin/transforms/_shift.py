"""The arithmetic of :meth:`RewardOffset.shift <torchrl_coin.RewardOffset.shift>` beside
its formula: the terminal flags as the shift reads them, ``gamma^k`` of an n-step
reward, and the constants a shift reads (``B``, ``V_T``, ``gamma V_T``, 0), kept per
device and dtype until the transform's state changes."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import torch
from tensordict.utils import NestedKey

if TYPE_CHECKING:
    from torchrl_coin.transforms.reward_offset import RewardOffset

__all__ = ["ShiftConstants", "discount_k", "refuse_unvalued_terminals", "terminal_flags"]

#: whether Dynamo is tracing (bound once: the sample path asks on every call)
_is_compiling = torch.compiler.is_compiling


def terminal_flags(
    reward: torch.Tensor, terminated: torch.Tensor | None, terminal: str, key: NestedKey
) -> torch.Tensor:
    """The terminal flags as a bool tensor of ``reward``'s shape and device (every
    terminal mode but plain needs them: ``terminal`` and the flag's ``key`` name what is
    missing)."""
    if terminated is None:
        raise KeyError(
            f"RewardOffset(terminal={terminal!r}) needs the terminal flag "
            f"{key!r} next to the reward; it is missing."
        )
    if terminated.shape != reward.shape:
        terminated = terminated.reshape(reward.shape)
    # is_cpu first: a device comparison builds two device objects
    if not (terminated.is_cpu and reward.is_cpu) and terminated.device != reward.device:
        terminated = terminated.to(reward.device)
    if terminated.dtype != torch.bool:
        terminated = terminated.bool()
    return terminated


def refuse_unvalued_terminals(terminated: torch.Tensor, terminal: str) -> None:
    """Without ``gamma`` a terminal transition has no value to bootstrap from: raises
    if ``terminated`` flags one (a host read, only while ``gamma`` is unset)."""
    if bool(terminated.any()):
        raise ValueError(
            f"RewardOffset(terminal={terminal!r}): a terminal transition's shifted "
            "reward needs the loss's discount factor, and gamma is not set; pass "
            "gamma=<the loss's gamma>, or build the controller first "
            "(DualCOIN.from_loss(loss, replay_buffer) sets it)."
        )


def discount_k(reward: torch.Tensor, steps: torch.Tensor, gamma: float | None) -> torch.Tensor:
    """``gamma^k`` for the n-step rewards ``reward`` that sum ``steps`` real steps."""
    if gamma is None:
        raise ValueError(
            "RewardOffset: the batch holds n-step rewards ('steps_to_next_obs' is set, "
            "e.g. by MultiStepTransform); pass gamma=<the loss's gamma> so that the "
            "offset of a k-step reward is B (1 - gamma^k) / (1 - gamma)."
        )
    return torch.full_like(reward, gamma) ** steps.reshape(reward.shape).to(reward.dtype)


class ShiftConstants:
    """The offset ``B``, the terminal value ``V_T``, the 1-step bootstrap ``gamma V_T``
    and a zero of a :class:`~torchrl_coin.RewardOffset`, on a device in a dtype.

    The state lives where the transform is (``.to(device)``); batches sampled on another
    device (a storage on the GPU, a transform on the CPU) get a copy that is kept and made
    again only when a buffer of the transform has changed (their in-place version counters
    say so, a host-side check), so a sample costs no copy between devices while the
    offset stays. :meth:`clear` drops the copy (the discount changed).
    """

    def __init__(self) -> None:
        # (device, dtype, (name, buffer, its version) of each buffer read, the constants)
        self._made: tuple[Any, ...] | None = None

    def clear(self) -> None:
        """Forgets the constants kept (they are made again at the next :meth:`get`)."""
        self._made = None

    def get(
        self, owner: RewardOffset, device: torch.device, dtype: torch.dtype
    ) -> tuple[torch.Tensor, ...]:
        """``owner``'s constants on ``device`` in ``dtype`` (the kept ones where nothing
        they are made from has changed)."""
        if _is_compiling():
            return compute_constants(owner, device, dtype)
        buffers = owner._buffers
        made = self._made
        if made is not None and made[0] == device and made[1] == dtype:
            for name, held, version in made[2]:
                tensor = buffers[name]
                if tensor is not held or tensor._version != version:
                    break
            else:
                return made[3]
        made_from = tuple(
            (name, buffers[name], cast(torch.Tensor, buffers[name])._version)
            for name in state_names(owner)
        )
        constants = compute_constants(owner, device, dtype)
        self._made = (device, dtype, made_from, constants)
        return constants


def state_names(owner: RewardOffset) -> tuple[str, ...]:
    """The buffers of ``owner`` its constants are made from."""
    names: tuple[str, ...] = ("offset", "step_reward_cap")
    names += ("absorbing_value",) if owner.terminal == "absorbing" else ()
    names += ("ending_reward_max",) if owner.ending_floor else ()
    names += ("charge_base",) if owner.iteration_charge else ()
    return names


@torch.no_grad()
def compute_constants(
    owner: RewardOffset, device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``B``, ``V_T``, the 1-step bootstrap ``gamma * V_T`` and a zero, on ``device``
    in ``dtype``."""
    if owner.gamma is None and owner.terminal != "plain":  # not read: see shift
        v_abs = torch.zeros((), device=device, dtype=dtype)
    else:
        v_abs = owner.terminal_value().to(device=device, dtype=dtype)
    gamma = 0.0 if owner.gamma is None else owner.gamma
    return (
        owner.offset.to(device=device, dtype=dtype),
        v_abs,
        gamma * v_abs,
        torch.zeros((), device=device, dtype=dtype),
    )
