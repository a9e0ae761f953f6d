"""The recommended configuration with the collector and buffer on the CPU and the learner
elsewhere (``meta`` stands in for a GPU; CUDA too where there is one), its host reads, and
the sample-time shift under ``torch.compile``."""

from __future__ import annotations

import contextlib
import os
import sys

import pytest
import torch
from _offset_batches import dqn_loss
from _versions import NEEDS_TENSORDICT_015
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import make_trigger

GAMMA = 0.99
PACKAGE = os.sep + "torchrl_coin" + os.sep
#: trigger settings that measure every 20 frames after 10 updates
TRIGGER = {"min_updates": 10, "check_every": 20, "recent": 50}


def _frames(n: int, g: torch.Generator) -> TensorDict:
    terminated = torch.zeros(n, 1, dtype=torch.bool)
    terminated[n // 2] = True
    return TensorDict(
        {
            "observation": torch.randn(n, 4, generator=g),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,), generator=g), 2),
            "next": {
                "observation": torch.randn(n, 4, generator=g),
                "reward": torch.ones(n, 1),
                "terminated": terminated,
                "done": terminated.clone(),
                "truncated": torch.zeros_like(terminated),
                "episode_reward": torch.full((n, 1), 5.0),
            },
        },
        [n],
    )


def _parts():
    loss = dqn_loss(GAMMA, in_features=4, hidden=16)
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(2_000), batch_size=32, transform=offset)
    coin = DualCOIN.from_loss(loss, rb, trigger=make_trigger("converged", **dict(TRIGGER)))
    return loss, rb, coin


@contextlib.contextmanager
def _host_reads(counts: list):
    """Counts host reads (``item``, ``tolist``, ``bool``/``float``/``int`` of a tensor and
    boolean-mask indexing) whose Python stack passes through the package's files."""
    names = ("item", "tolist", "__bool__", "__float__", "__int__")
    saved = {name: getattr(torch.Tensor, name) for name in names}
    getitem = torch.Tensor.__getitem__

    def from_package() -> bool:
        frame = sys._getframe(2)
        while frame is not None:
            if PACKAGE in frame.f_code.co_filename:
                return True
            frame = frame.f_back
        return False

    def counted(name):
        def read(self, *args, **kwargs):
            if from_package():
                counts.append(name)
            return saved[name](self, *args, **kwargs)

        return read

    def masked(self, index):
        if isinstance(index, torch.Tensor) and index.dtype == torch.bool and from_package():
            counts.append("mask")
        return getitem(self, index)

    for name in names:
        setattr(torch.Tensor, name, counted(name))
    torch.Tensor.__getitem__ = masked
    try:
        yield counts
    finally:
        for name in names:
            setattr(torch.Tensor, name, saved[name])
        torch.Tensor.__getitem__ = getitem


def test_no_host_read_on_the_sample_path_and_two_per_fold_of_observed_batches():
    g = torch.Generator().manual_seed(0)
    loss, rb, coin = _parts()
    for _ in range(30):
        batch = _frames(10, g)
        coin.observe(batch)
        rb.extend(batch)
    coin.observe_loss()
    coin.step()  # the start offset is set
    reads: list = []
    with _host_reads(reads):
        for _ in range(200):
            sample = rb.sample()
            loss(sample)
            coin.observe_loss(sample)
    assert reads == []  # transform forward, observe_loss: nothing waits for the device
    with _host_reads(reads):
        for _ in range(20):
            coin.observe(_frames(10, g))  # one episode ends in each
    assert reads == []  # observe copies the signals and keeps them pending
    with _host_reads(reads):
        assert coin.episodes == 30 + 20  # a fold: all the pending batches at once
    # one read of three flags (finite rewards, an ending, a non-finite return), one of
    # the ended episodes' returns, for the 20 batches together
    assert len(reads) == 2
    reads.clear()
    with _host_reads(reads):
        for _ in range(30):
            coin.observe(_frames(10, g))  # 300 frames: a fold once 256 are pending
    assert len(reads) == 2
    reads.clear()
    with _host_reads(reads):
        rb.extend(_frames(10, g))  # a CPU write: read on the host, where nothing waits
    # its rewards and terminal flags, and the largest ending reward so far (one ended)
    assert reads == ["tolist", "tolist", "__float__"]
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    offset.to("meta")  # the statistics where an accelerator's storage keeps them
    reads.clear()
    with _host_reads(reads):
        frames = _frames(10, g).to("meta")
        offset.observe_rewards(frames["next", "reward"], frames["next", "terminated"])
    assert reads == []  # the write path gathers them with tensor ops on that device


def test_the_counter_sees_a_read_in_the_package():
    reads: list = []
    with _host_reads(reads):
        RewardOffset(0.5, terminal="plain").median_step_reward()  # no read: not a median cap
        RewardOffset(
            0.5, terminal="capped", cap="median", gamma=GAMMA, ending_floor=False
        ).median_step_reward()
    assert reads == ["__float__"]


def _learner_on(device: str):
    g = torch.Generator().manual_seed(0)
    loss, rb, coin = _parts()
    loss.to(device)  # the learner moves; collector, buffer and transform stay on the CPU
    return g, loss, rb, coin


def _run_on_learner(device: str, g, loss, rb, coin) -> None:
    for _ in range(12):
        batch = _frames(10, g)
        coin.observe(batch)
        rb.extend(batch)
        for _ in range(5):
            sample = rb.sample().to(device)
            loss(sample)["loss"]
            coin.observe_loss(sample)
        coin.step()


@contextlib.contextmanager
def _meta_reads_as_zero():
    """A meta tensor has no value to read back: read it as 0 (what a GPU would return
    is not the point here, where it is computed is)."""
    item, to_float = torch.Tensor.item, torch.Tensor.__float__

    def meta_item(self):
        return 0.0 if self.is_meta else item(self)

    def meta_float(self):
        return 0.0 if self.is_meta else to_float(self)

    torch.Tensor.item, torch.Tensor.__float__ = meta_item, meta_float
    try:
        yield
    finally:
        torch.Tensor.item, torch.Tensor.__float__ = item, to_float


@NEEDS_TENSORDICT_015
def test_a_learner_on_another_device_runs_converged_measurements():
    g, loss, rb, coin = _learner_on("meta")
    with _meta_reads_as_zero():
        _run_on_learner("meta", g, loss, rb, coin)
    assert coin.trigger.updates >= 50  # measured, on the learner's device
    assert coin.probe.states.device == torch.device("cpu")  # kept where they were collected


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_a_learner_on_cuda_runs_converged_measurements():
    g, loss, rb, coin = _learner_on("cuda")
    _run_on_learner("cuda", g, loss, rb, coin)
    assert coin.trigger.updates >= 50


def test_batches_on_another_device_than_the_transform_reuse_one_copy_of_its_state():
    offset = RewardOffset(0.5, terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    reward, terminated = torch.ones(4, 1, device="meta"), torch.zeros(4, 1, dtype=torch.bool)
    first = offset._constants(reward.device, reward.dtype)
    assert all(c.device.type == "meta" for c in first)
    assert offset._constants(reward.device, reward.dtype) is first  # no new copy
    offset.shift(reward, terminated.to("meta"))
    offset.offset.add_(0.25)  # the state changed: one new copy
    assert offset._constants(reward.device, reward.dtype) is not first


def test_the_shift_and_the_sample_path_compile_without_graph_breaks():
    dynamo = pytest.importorskip("torch._dynamo")
    offset = RewardOffset(0.5, terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    offset.observe_rewards(torch.rand(64, 1), torch.rand(64, 1) < 0.1)
    reward, terminated = torch.rand(32, 1), torch.rand(32, 1) < 0.2
    expected = offset.shift(reward, terminated)
    try:
        explained = dynamo.explain(offset.shift)(reward, terminated)
    except Exception as err:  # a torch build whose dynamo does not run here
        pytest.skip(f"torch._dynamo.explain unavailable: {err}")
    assert explained.graph_break_count == 0, explained.break_reasons
    torch.testing.assert_close(offset.shift(reward, terminated), expected)
    batch = TensorDict({"next": {"reward": reward, "terminated": terminated}}, [32])
    explained = dynamo.explain(offset.forward)(batch.clone())  # the buffer's sample path
    assert explained.graph_break_count == 0, explained.break_reasons
    torch.testing.assert_close(offset(batch.clone())["next", "reward"], expected)
