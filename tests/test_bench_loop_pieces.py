"""The loop-pieces benchmark runs its sides and sums COIN's own calls and the cost of a
buffer transform that does nothing."""

from __future__ import annotations

import json

import loop_pieces  # benchmarks/ is on the path (conftest.py)
import pytest


@pytest.mark.slow
def test_loop_pieces_reports_coin_calls_and_the_noop_transform(tmp_path):
    out = tmp_path / "p.json"
    argv = ["--steps", "1100", "--repeats", "1", "--floor", "--json", str(out)]
    assert loop_pieces.main(argv) == 0
    result = json.loads(out.read_text())
    extra = result["coin_minus_egreedy_us_per_step"]
    assert result["coin_calls_us_per_step"] == pytest.approx(
        sum(extra[k] for k in loop_pieces.COIN_CALLS)
    )
    egreedy = result["median_us_per_step"]["egreedy"]["total"]
    assert result["ratio_by_coin_calls"] == pytest.approx(
        egreedy / (egreedy + result["coin_calls_us_per_step"])
    )
    coin = result["median_us_per_step"]["dual-coin-egreedy"]
    assert coin["coin.observe"] > 0 and coin["coin.step"] > 0  # the controller was timed
    assert "coin.observe" not in result["median_us_per_step"]["egreedy"] or (
        result["median_us_per_step"]["egreedy"]["coin.observe"] == 0.0
    )
    noop = result["median_us_per_step"][loop_pieces.FLOOR]
    assert "coin.observe" not in noop or noop["coin.observe"] == 0.0  # epsilon-greedy
    assert result["noop_transform_us_per_step"] == pytest.approx(
        sum(noop[k] - result["median_us_per_step"]["egreedy"][k] for k in ("extend", "sample"))
    )
