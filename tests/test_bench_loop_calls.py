"""The loop-calls benchmark counts each side's Python-level calls and exceptions."""

from __future__ import annotations

import json

import loop_calls  # benchmarks/ is on the path (conftest.py)
import pytest


@pytest.mark.slow
def test_loop_calls_counts_calls_and_exceptions_per_side(tmp_path):
    out = tmp_path / "c.json"
    assert loop_calls.main(["--steps", "200", "--exceptions", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    calls = result["calls_per_step"]
    assert set(calls) == set(loop_calls.SIDES) and all(n > 100 for n in calls.values())
    assert result["coin_extra_calls_per_step"] == pytest.approx(
        calls["dual-coin-egreedy"] - calls["egreedy"]
    )
    for counts in result["exception_events"].values():
        assert all(n > 0 and " " in where and ":" in where for where, n in counts.items())
    assert result["code"]["commit"] is not None
