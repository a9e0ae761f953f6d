"""The instruction-count benchmark reads cachegrind's totals and reports per-step differences."""

from __future__ import annotations

import json

import instruction_counts  # benchmarks/ is on the path (conftest.py)

SUMMARY = """==3015== I   refs:      16,985,730,564
==3015== I1  misses:       313,377,177
==3015== LLi misses:        75,015
==3015== D   refs:       7,664,200,601  (5,218,782,529 rd   + 2,445,418,072 wr)
==3015== D1  misses:       201,245,904  (  180,956,472 rd   +    20,289,432 wr)
==3015== LL misses:          5,119,373  (    1,187,177 rd   +     3,932,196 wr)
"""


def test_totals_reads_the_summary_lines():
    assert instruction_counts.totals(SUMMARY) == {
        "instructions": 16_985_730_564,
        "I1 misses": 313_377_177,
        "D1 misses": 201_245_904,
        "LL misses": 5_119_373,
    }


class _Done:
    def __init__(self, log: str) -> None:
        self.log, self.returncode = log, 0

    def communicate(self):
        return self.log, None


def test_per_step_counts_are_the_difference_over_the_steps_between_runs(tmp_path, monkeypatch):
    def fake(side, steps, cpu, out_dir):  # COIN: 10 instructions a step more
        per_step = 110 if side == "dual-coin-egreedy" else 100
        return _Done(
            f"I   refs: {steps * per_step}\nI1  misses: {steps}\nD1  misses: {2 * steps}\n"
            f"LL misses: {steps // 100}\n"
        )

    monkeypatch.setattr(instruction_counts, "count", fake)
    out = tmp_path / "c.json"
    assert instruction_counts.main(["--short", "1000", "--long", "1500", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["per_learning_step"]["dual-coin-egreedy"]["instructions"] == 110
    assert result["per_learning_step"]["egreedy"]["instructions"] == 100
    assert result["coin_over_egreedy"]["instructions"] == 1.1
