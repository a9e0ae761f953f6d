"""The probe's window of recent batches: the ring keeps what a list of whole batches keeps."""

from __future__ import annotations

import torch
from tensordict import NonTensorData, TensorDict

from torchrl_coin.coin._window import RecentWindow


def _batch(n: int, start: int, width: int = 2) -> TensorDict:
    x = torch.arange(start, start + n, dtype=torch.float32).unsqueeze(-1).expand(n, width)
    return TensorDict(
        {"obs": x.clone(), "next": {"reward": x[:, :1] * 10, "done": x[:, :1] > 3}},
        batch_size=[n],
    )


def _reference(batches: list[TensorDict], keep: int) -> TensorDict:
    """The fewest latest whole batches that hold ``keep`` frames, concatenated."""
    kept: list[TensorDict] = []
    for b in batches:
        kept.append(b)
        while sum(k.numel() for k in kept) - kept[0].numel() >= keep:
            kept.pop(0)
    return torch.cat(kept, 0)


def _same(a: TensorDict, b: TensorDict) -> bool:
    keys = sorted(a.keys(True, True), key=str)
    return keys == sorted(b.keys(True, True), key=str) and all(
        torch.equal(a.get(k), b.get(k)) for k in keys
    )


def test_the_ring_keeps_the_latest_whole_batches_through_wraps_and_growth():
    g = torch.Generator().manual_seed(0)
    sizes = [int(n) for n in torch.randint(1, 6, (60,), generator=g)] + [9, 1, 12, 2, 3]
    w, seen, start = RecentWindow(), [], 0
    for n in sizes:
        b = _batch(n, start)
        start += n
        keys = tuple(b.keys(True, True))
        w.append_leaves(keys, tuple(b.get(k) for k in keys), n, b.device, 7)
        seen.append(b)
        assert _same(w.batch(), _reference(seen, 7))
        assert w.frames == _reference(seen, 7).numel()
    assert w._entries is None  # all of it in the ring


def test_the_window_copies_what_it_keeps():
    w = RecentWindow()
    b = _batch(3, 0)
    keys = tuple(b.keys(True, True))
    w.append_leaves(keys, tuple(b.get(k) for k in keys), 3, b.device, 4)
    b.get("obs").fill_(-1.0)  # the collector reuses its buffer
    assert torch.equal(w.batch()["obs"][:, 0], torch.tensor([0.0, 1.0, 2.0]))
    out = w.batch()
    out.get("obs").fill_(5.0)  # a read is new tensors
    assert torch.equal(w.batch()["obs"][:, 0], torch.tensor([0.0, 1.0, 2.0]))


def test_another_dtype_falls_back_to_entries_with_the_same_window():
    w, seen, start = RecentWindow(), [], 0
    for n, dtype in (
        (2, torch.float32),
        (3, torch.float32),
        (2, torch.float64),
        (4, torch.float64),
    ):
        b = _batch(n, start).apply(
            lambda t, dtype=dtype: t.to(dtype) if t.is_floating_point() else t
        )
        start += n
        w.append_td(b, 5)
        seen.append(b)
        assert _same(w.batch(), _reference(seen, 5)) and w.frames == _reference(seen, 5).numel()
    assert w._entries is not None


def test_non_tensor_leaves_are_kept_as_entries():
    w = RecentWindow()
    for start in (0, 2):
        b = _batch(2, start)
        b.set("note", NonTensorData("x", batch_size=[2]))
        w.append_td(b, 3)
    assert w._entries is not None and w.frames == 4
    got = w.batch()
    assert torch.equal(got["obs"][:, 0], torch.arange(4.0)) and "note" in got.keys()


def test_entries_round_trip_and_an_old_window_loads():
    w, start = RecentWindow(), 0
    for n in (2, 3, 1, 4):
        b = _batch(n, start)
        start += n
        w.append_td(b, 6)
    entries = w.entries()
    assert [len(e["obs"]) for e in entries] == [3, 1, 4]  # 3 + 1 + 4 >= 6, 1 + 4 < 6
    loaded = RecentWindow()
    loaded.load([TensorDict.from_dict(e, batch_size=[len(e["obs"])]) for e in entries])
    assert _same(loaded.batch(), w.batch()) and loaded.frames == w.frames
    # both go on the same way
    for win in (w, loaded):
        b = _batch(2, 100)
        win.append_td(b, 6)
    assert _same(loaded.batch(), w.batch())
