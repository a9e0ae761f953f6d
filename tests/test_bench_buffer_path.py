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
