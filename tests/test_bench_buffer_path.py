"""The buffer-path benchmark runs and reports the three buffers it compares."""

from __future__ import annotations

import json

import buffer_path  # benchmarks/ is on the path (conftest.py)


def test_buffer_path_reports_each_buffer(tmp_path):
    out = tmp_path / "b.json"
    assert buffer_path.main(["--rounds", "1", "--calls", "5", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert set(result["median_us_per_call"]) == set(buffer_path.SIDES)
    for side in buffer_path.SIDES:
        assert result["median_us_per_call"][side]["extend"] > 0
        assert result["median_us_per_call"][side]["sample"] > 0


def test_buffers_hold_the_same_frames_and_only_the_offset_shifts():
    buffers = {side: buffer_path.make_buffer(side, 100) for side in buffer_path.SIDES}
    for i in range(60):
        for rb in buffers.values():
            rb.extend(buffer_path.frame(i))
    index = list(range(60))
    raw = buffers["no transform"].storage[index]
    for rb in buffers.values():
        assert (rb.storage[index]["next", "reward"] == raw["next", "reward"]).all()
    noop = buffers["no-op transform"]._transform(raw.clone())
    assert (noop["next", "reward"] == raw["next", "reward"]).all()
    shifted = buffers["RewardOffset()"]._transform(raw.clone())
    assert (shifted["next", "reward"] != raw["next", "reward"]).any()


def test_a_write_of_several_frames_continues_the_one_frame_writes():
    ten = buffer_path.frame(4, 10)  # frames 40-49, an ending at 49
    assert ten.batch_size == (10,)
    assert ten["next", "terminated"].reshape(-1).tolist() == [False] * 9 + [True]
    assert ten["action"].argmax(-1).tolist() == [0, 1] * 5
    one = buffer_path.frame(49)
    assert one["next", "terminated"].item() and one["action"].argmax(-1).item() == 1


def test_buffer_path_writes_several_frames_per_call(tmp_path):
    out = tmp_path / "b.json"
    argv = ["--rounds", "1", "--calls", "3", "--frames", "10", "--json", str(out)]
    assert buffer_path.main(argv) == 0
    assert json.loads(out.read_text())["frames_per_write"] == 10


def test_plain_buffers_are_torchrl_s_own_around_the_transform_as_given(tmp_path):
    from torchrl.data import LazyTensorStorage

    rb = buffer_path.make_buffer("RewardOffset()", 100, plain=True)
    assert isinstance(rb.storage, LazyTensorStorage)
    assert type(rb._transform[0]).__name__ == "RewardOffset"
    out = tmp_path / "b.json"
    argv = ["--rounds", "1", "--calls", "3", "--frames", "10", "--plain", "--json", str(out)]
    assert buffer_path.main(argv) == 0
    assert json.loads(out.read_text())["buffer"].startswith("plain")
