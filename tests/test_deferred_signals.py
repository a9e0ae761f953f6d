"""The signals of observed batches are folded late, with the numbers an eager hand-over
gives: a run that folds after every ``observe`` and one that folds only where a decision
or a read needs it (or every 256 frames) make the same decisions and end in the same
state, for each kind of trigger."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import (
    AnyOf,
    DispersionTrigger,
    OffsetGuard,
    ScaledStart,
    ScheduleTrigger,
    TDErrorTrigger,
)
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.probes import ValueProbe

GAMMA = 0.9


def _converged(**kw: Any) -> ConvergedTrigger:
    settings = dict(threshold=100.0, min_updates=20, min_value_change=0.0, absorbed=0.0)
    settings.update(check_every=15, recent=30, num_probe=8)
    return ConvergedTrigger(**{**settings, **kw})


#: name -> the controller's keyword arguments beside the loss and the buffer
CONFIGS: dict[str, Any] = {
    "recommended": lambda: {"trigger": _converged()},
    "dispersion": lambda: {
        "trigger": DispersionTrigger(threshold=10.0, window=2, min_episodes_between=2),
        "start": ScaledStart(basis=None, floor=None),
        "bonus_rule": "scaled",
    },
    "episodes-guarded": lambda: {
        "trigger": ScheduleTrigger(3),
        "bonus_rule": 0.3,
        "start": None,
        "guard": OffsetGuard(max_offset_ratio=2.0),
    },
    "steps-or-converged": lambda: {
        "trigger": AnyOf(ScheduleTrigger(40, unit="steps"), _converged(value_drop="horizon")),
        "bonus_rule": 0.2,
    },
    "td-error": lambda: {
        "trigger": TDErrorTrigger(100.0, window=5, relative=False),
        "start": ScaledStart(basis="bound"),
    },
}


def _batch(g: torch.Generator, n: int, t: int) -> TensorDict:
    ends = torch.rand(n, 1, generator=g) < 0.2
    terminated = ends & (torch.rand(n, 1, generator=g) < 0.7)
    return TensorDict(
        {
            "observation": torch.randn(n, 3, generator=g),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,), generator=g), 2),
            "next": {
                "observation": torch.randn(n, 3, generator=g),
                "reward": torch.randn(n, 1, generator=g) + 0.5,
                "done": ends,
                "terminated": terminated,
                "truncated": ends & ~terminated,
                "episode_reward": torch.randn(n, 1, generator=g) * 3 + t * 0.01,
            },
        },
        [n],
    )


def _run(config: str, eager: bool) -> tuple[list, dict]:
    torch.manual_seed(0)
    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(2_000), batch_size=8, transform=RewardOffset())
    coin = DualCOIN.from_loss(loss, rb, **CONFIGS[config]())
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(1)
    log = []
    for t in range(400):
        batch = _batch(g, (1, 1, 3, 7)[t % 4], t)
        coin.observe(batch)
        if eager:
            coin.signals.fold()
        rb.extend(batch)
        if len(rb) >= 16:
            sample = rb.sample()
            out = loss(sample)
            optim.zero_grad()
            out["loss"].backward()
            optim.step()
            coin.observe_loss(sample)
        log.append((coin.step(), coin.offset))
        if t % 97 == 0:
            log.append(sorted(coin.metrics().items()))
    return log, coin.state_dict()


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)  # nan == nan


@pytest.mark.parametrize("config", sorted(CONFIGS))
def test_late_folds_make_the_decisions_of_an_eager_hand_over(config):
    late_log, late_state = _run(config, eager=False)
    eager_log, eager_state = _run(config, eager=True)
    assert _same(late_log, eager_log)
    assert _same(late_state, eager_state)
    if config != "td-error":  # the TD-error trigger's threshold is not met by these updates
        assert late_state["coin"]["iterations"] > 0, "the configuration should iterate"


def test_the_window_kept_as_leaves_is_the_window_kept_as_tensordicts():
    g = torch.Generator().manual_seed(0)
    keys = ["observation", ("next", "reward"), ("next", "terminated")]
    as_tds, as_leaves = ValueProbe(4), ValueProbe(4)
    for n in (2, 1, 3, 1, 2):
        batch = _batch(g, n, 0)
        as_tds.keep_recent(batch, 5, keys)
        leaves = tuple(batch.get(k).clone() for k in keys)
        as_leaves.keep_recent_leaves(tuple(keys), leaves, n, batch.device, 5)
    expected, got = as_tds.recent_batch(), as_leaves.recent_batch()
    assert expected is not None and got is not None and got.batch_size == (6,)
    assert all(torch.equal(expected.get(k), got.get(k)) for k in keys)
    assert _same(as_tds.state_dict()["recent"], as_leaves.state_dict()["recent"])


def test_observe_makes_no_host_read_and_a_read_folds():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=GAMMA,
        bonus_rule=0.5,
        trigger=ScheduleTrigger(100),
        start=None,
        guard=OffsetGuard(max_offset_ratio=1.0),
    )
    g = torch.Generator().manual_seed(0)
    batch = _batch(g, 5, 0)
    batch["next", "reward"][2] = -4.0
    coin.observe(batch)
    assert coin.signals.pending_frames == 5 and coin.frames == 5
    assert coin.reward_scale == 4.0  # the read folds first
    assert coin.signals.pending_frames == 0
