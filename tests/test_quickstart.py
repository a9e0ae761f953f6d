"""The quick start of README.md and docs/quickstart.rst: the same code, and it runs.

Both files mark the block with a first line ``# quickstart``. The test runs it with a
smaller frame budget (``TOTAL_FRAMES`` rewritten) and checks what a user would see.
"""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MARK = "# quickstart"
BUDGET_LINE = re.compile(r"^TOTAL_FRAMES = [0-9_]+$", re.MULTILINE)


def readme_block() -> str:
    """The fenced ``python`` block of README.md whose first line is the marker."""
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"^```python\n(.*?)^```$", text, re.DOTALL | re.MULTILINE)
    found = [b for b in blocks if b.startswith(MARK + "\n")]
    assert len(found) == 1, f"README.md: expected one python block starting {MARK!r}"
    return found[0]


def rst_block() -> str:
    """The ``code-block:: python`` of docs/quickstart.rst whose first line is the marker."""
    lines = (ROOT / "docs" / "quickstart.rst").read_text().splitlines()
    start = [i for i, line in enumerate(lines) if line.strip() == MARK]
    assert len(start) == 1, f"docs/quickstart.rst: expected one {MARK!r} line"
    i = start[0]
    assert lines[i - 2].strip() == ".. code-block:: python", "marker not first in its code-block"
    body = []
    for line in lines[i:]:
        if line and not line.startswith("   "):  # the first unindented line ends the block
            break
        body.append(line)
    while body and not body[-1].strip():
        body.pop()
    return textwrap.dedent("\n".join(body)) + "\n"


def test_readme_and_docs_quickstart_are_the_same_code():
    readme, rst = readme_block(), rst_block()
    assert readme == rst
    assert len(BUDGET_LINE.findall(readme)) == 1, "the block must set TOTAL_FRAMES once"


@pytest.mark.slow
def test_quickstart_runs_and_learns_with_coin(capsys):
    code = BUDGET_LINE.sub("TOTAL_FRAMES = 1_000", readme_block())
    namespace: dict = {"__name__": "__quickstart__"}
    exec(compile(code, "README.md:quickstart", "exec"), namespace)
    coin, buffer, returns = namespace["coin"], namespace["buffer"], namespace["returns"]

    assert len(buffer) == 1_000  # every collected frame was stored
    assert len(returns) > 0 and all(r >= 1 for r in returns)  # episodes ended, RewardSum read
    assert coin.episodes == len(returns)  # DualCOIN saw the same finished episodes
    assert isinstance(coin.offset, float) and math.isfinite(coin.offset)
    assert coin.offset >= 0.1  # starts at eps_b and only rises
    assert math.isfinite(namespace["loss"].item())  # 500 gradient steps ran
    # the buffer's transform is the offset: sampled rewards are the raw ones minus B
    sample = buffer.sample()
    assert sample["next", "reward"].max().item() <= 1.0 - coin.offset + 1e-6
    out = capsys.readouterr().out
    assert "episodes, last 10 returns" in out and "COIN iterations" in out
