"""The ways to build :class:`~torchrl_coin.DualCOIN` from a TorchRL loss: the recommended
configuration (:meth:`~torchrl_coin.DualCOIN.from_loss`) and the named presets
(:meth:`~torchrl_coin.DualCOIN.paper`, :meth:`~torchrl_coin.DualCOIN.reference`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from torchrl_coin.coin._checks import _find_offset, _loss_gamma
from torchrl_coin.coin._removed import check_removed
from torchrl_coin.coin.bonus import DualBonus
from torchrl_coin.transforms.reward_offset import RewardOffset

if TYPE_CHECKING:
    from torchrl_coin.coin.dual import DualCOIN

__all__ = ["from_loss", "paper", "reference"]


def from_loss(
    cls: type[DualCOIN],
    loss_module: Any,
    replay_buffer: Any,
    reward_offset: RewardOffset | None = None,
    **kwargs: Any,
) -> DualCOIN:
    """Builds the controller from a TorchRL loss: its discount and its value network.

    ``gamma`` is read from the loss's value estimator (call
    ``loss.make_value_estimator(gamma=...)`` first) and the value network is the
    loss's; the ``reward_offset`` defaults to the first :class:`RewardOffset` among
    the replay buffer's transforms. Other keyword arguments go to the constructor;
    with none, this is the recommended configuration.

    Examples:
        >>> from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> qnet = QValueActor(MLP(in_features=4, out_features=2, num_cells=[8]),
        ...                    in_keys=["observation"], spec=OneHot(2))
        >>> loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
        >>> loss.make_value_estimator(gamma=0.98)
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(1000), transform=RewardOffset())
        >>> coin = DualCOIN.from_loss(loss, rb)
        >>> coin.gamma, coin.reward_offset is rb.transform[0]
        (0.98, True)
    """
    gamma = _loss_gamma(loss_module, "DualCOIN.from_loss")
    if "gamma" in kwargs and not math.isclose(float(kwargs["gamma"]), gamma, rel_tol=1e-6):
        raise ValueError(
            f"DualCOIN.from_loss: gamma={kwargs['gamma']} differs from the loss's "
            f"gamma={gamma}; leave gamma out, it is read from the loss."
        )
    kwargs.pop("gamma", None)
    if reward_offset is None:
        reward_offset = _find_offset(replay_buffer)
    value_network = getattr(loss_module, "value_network", None)
    if value_network is None:
        raise ValueError("DualCOIN.from_loss: the loss has no value_network attribute.")
    return cls(
        reward_offset,
        value_network,
        replay_buffer,
        gamma=gamma,
        loss_module=loss_module,
        **kwargs,
    )


def paper(
    cls: type[DualCOIN],
    loss_module: Any,
    replay_buffer: Any,
    reward_offset: RewardOffset | None = None,
    *,
    horizon: int,
    eps_b: float = 0.1,
    **overrides: Any,
) -> DualCOIN:
    """The paper's dual-COIN (Section 5), built from a TorchRL loss as :meth:`from_loss`.

    COIN iterations happen when the returns of recent episodes are stable (footnote 5:
    ``trigger="dispersion"``, :class:`~torchrl_coin.coin.DispersionTrigger`'s defaults);
    each adds ``b_dual`` (a :class:`~torchrl_coin.coin.DualBonus` with ``T = horizon``);
    the offset starts at ``eps_b`` (no scaled start). Pair it with
    ``RewardOffset(terminal="plain")`` in the replay buffer for the paper's ``r - B``,
    and act greedily.

    Args:
        loss_module: the TorchRL loss (``DQNLoss``), with its value estimator made.
        replay_buffer: the replay buffer, with a :class:`~torchrl_coin.RewardOffset`
            among its transforms (or pass ``reward_offset``).
        reward_offset (RewardOffset, optional): the offset transform, if not the buffer's.

    Keyword Args:
        horizon (int): the horizon ``T`` of ``b_dual`` (the env's time limit).
        eps_b (float, optional): ``eps_b`` of ``b_dual`` and the initial offset.
            Defaults to ``0.1``.
        **overrides: other constructor arguments; they replace the preset's.

    Examples:
        >>> from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> qnet = QValueActor(MLP(in_features=4, out_features=2, num_cells=[8]),
        ...                    in_keys=["observation"], spec=OneHot(2))
        >>> loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(1000),
        ...                   transform=RewardOffset(terminal="plain"))
        >>> coin = DualCOIN.paper(loss, rb, horizon=500)
        >>> coin
        DualCOIN(offset=0.1000, iterations=0, trigger=DispersionTrigger, bonus_rule=DualBonus)
    """
    check_removed("DualCOIN.paper", overrides)
    if reward_offset is None:
        reward_offset = _find_offset(replay_buffer)
    gamma = _loss_gamma(loss_module, "DualCOIN.paper")
    settings: dict[str, Any] = {
        "trigger": "dispersion",
        "bonus_rule": DualBonus(gamma, horizon, eps_b),
        # eps_b where the RewardOffset holds no offset (an offset set there is kept)
        "start": None if float(reward_offset.offset) != 0.0 else float(eps_b),
    }
    return cls.from_loss(loss_module, replay_buffer, reward_offset, **{**settings, **overrides})


def reference(
    cls: type[DualCOIN],
    loss_module: Any,
    replay_buffer: Any,
    reward_offset: RewardOffset | None = None,
    **overrides: Any,
) -> DualCOIN:
    """The authors' reference code's effective behaviour, built as :meth:`from_loss`.

    At most one COIN iteration (``trigger="one-shot"``: the dispersion trigger, once),
    of the reference code's bonus ``0.1 * (max Q - min Q) * (1 - gamma) + eps_b``
    (``bonus_rule="reference"``), from an offset that starts at ``eps_b = 0.1``
    (``start=None``: no scaled start). The reference code shifts every reward alike
    (``RewardOffset(terminal="plain")``), acts greedily and regresses every action
    (:class:`~torchrl_coin.objectives.AllActionDQNLoss`); ``docs/reference_code.rst``
    says what differs.

    Args:
        loss_module: the TorchRL loss, with its value estimator made.
        replay_buffer: the replay buffer, with a :class:`~torchrl_coin.RewardOffset`
            among its transforms (or pass ``reward_offset``).
        reward_offset (RewardOffset, optional): the offset transform, if not the buffer's.

    Keyword Args:
        **overrides: other constructor arguments; they replace the preset's.

    Examples:
        >>> from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
        >>> from torchrl.modules import MLP, QValueActor
        >>> from torchrl.objectives import DQNLoss
        >>> from torchrl_coin import DualCOIN, RewardOffset
        >>> qnet = QValueActor(MLP(in_features=4, out_features=2, num_cells=[8]),
        ...                    in_keys=["observation"], spec=OneHot(2))
        >>> loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(1000),
        ...                   transform=RewardOffset(terminal="plain"))
        >>> DualCOIN.reference(loss, rb)
        DualCOIN(offset=0.1000, iterations=0, trigger=OneShotTrigger, bonus_rule=ReferenceBonus)
    """
    check_removed("DualCOIN.reference", overrides)
    settings: dict[str, Any] = {"trigger": "one-shot", "bonus_rule": "reference", "start": None}
    return cls.from_loss(loss_module, replay_buffer, reward_offset, **{**settings, **overrides})
