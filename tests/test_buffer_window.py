"""The converged trigger's window of recent transitions read from the replay buffer: the
same transitions, measurements and decisions as copies of the observed batches, where
the buffer is written batch by batch as they are observed; copies where its layout does
not say which transitions are the latest."""

from __future__ import annotations

from typing import Any

import pytest
import torch
from _offset_batches import dqn_loss
from tensordict import TensorDict
from test_deferred_signals import _batch as observed_batch
from torchrl.data import LazyTensorStorage, ListStorage, ReplayBuffer

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin.convergence import ConvergedTrigger
from torchrl_coin.coin.probes import BufferWindow

GAMMA = 0.9


def _batch(g: torch.Generator, n: int) -> TensorDict:
    return observed_batch(g, n, 0)


def _run(frames_per_batch: int, copies: bool, capacity: int = 2_000) -> tuple[list, Any]:
    torch.manual_seed(0)
    loss = dqn_loss(GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=8, transform=RewardOffset())
    trigger = ConvergedTrigger(
        threshold=100.0, min_updates=20, min_value_change=0.0, absorbed=0.0,
        check_every=15, recent=30, num_probe=8,
    )  # fmt: skip
    coin = DualCOIN.from_loss(loss, rb, trigger=trigger)
    assert isinstance(coin.meter.probe.window_source, BufferWindow)
    assert not coin.signals.keeps_window
    if copies:  # the window kept from the observed batches, as for a buffer of another layout
        coin.meter.probe.read_window_from(None)
        coin.signals.keeps_window = True
    optim = torch.optim.Adam(loss.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(1)
    log: list = []
    for _ in range(600 // frames_per_batch):
        batch = _batch(g, frames_per_batch)
        coin.observe(batch)
        rb.extend(batch)
        if len(rb) >= 16:
            sample = rb.sample()
            out = loss(sample)
            optim.zero_grad()
            out["loss"].backward()
            optim.step()
            coin.observe_loss(sample)
        log.append((coin.step(), coin.offset, coin.recent_td_error()))
    return log, coin


@pytest.mark.parametrize("frames_per_batch", [1, 5])
def test_the_buffer_window_measures_and_decides_as_the_copies_of_observed_batches(
    frames_per_batch,
):
    read, coin = _run(frames_per_batch, copies=False)
    kept, _ = _run(frames_per_batch, copies=True)
    assert read == kept
    assert coin.iterations > 0, "the configuration should iterate"
    assert coin.meter.probe.state_dict()["recent"] == []  # nothing copied per batch


def test_the_window_follows_the_writer_around_a_full_storage():
    read, coin = _run(1, copies=False, capacity=50)  # 600 frames through 50 slots
    kept, _ = _run(1, copies=True, capacity=50)
    assert [entry[2] for entry in read] == [entry[2] for entry in kept]  # the TD errors
    window = coin.meter.probe.recent_batch()
    assert window is not None and window.batch_size == (30,)


def test_the_window_is_the_latest_transitions_in_the_order_written():
    rb = ReplayBuffer(storage=LazyTensorStorage(7))
    window = BufferWindow.of(rb, 4)
    assert window is not None and window() is None  # an empty buffer: no window
    rb.extend(TensorDict({"x": torch.arange(3.0)}, [3]))
    assert window()["x"].tolist() == [0.0, 1.0, 2.0]  # fewer than asked for: all of them
    for start in (3, 6, 9):
        rb.extend(TensorDict({"x": torch.arange(start, start + 3.0)}, [3]))
    assert window()["x"].tolist() == [8.0, 9.0, 10.0, 11.0]  # across the wrap-around


def test_a_buffer_of_another_layout_keeps_copies_of_the_observed_batches():
    assert BufferWindow.of(ReplayBuffer(storage=ListStorage(10)), 5) is None
    loss = dqn_loss(GAMMA)
    rb = ReplayBuffer(storage=ListStorage(100), transform=RewardOffset())
    coin = DualCOIN.from_loss(loss, rb)
    assert coin.meter.probe.window_source is None and coin.signals.keeps_window
    g = torch.Generator().manual_seed(0)
    for _ in range(3):
        coin.observe(_batch(g, 4))
    window = coin.meter.probe.recent_batch()
    assert window is not None and window.batch_size == (12,)
