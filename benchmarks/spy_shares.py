"""Sampling profile of one suite job, and where its samples fall (2026-12-15).

``job`` runs the six-domain suite's CartPole-v1 job for one strategy (its own settings,
evaluation off), to be recorded with py-spy (``pip install py-spy``); ``shares`` reads
py-spy's raw (collapsed-stack) output and prints, for the first frame matching a regular
expression in each sample, how the samples under it split over its direct callees
(line numbers kept: two calls from one function are two rows).

Usage::

    py-spy record -r 100 -f raw -o spy.txt -- python benchmarks/spy_shares.py job dual-coin 20000
    python benchmarks/spy_shares.py shares spy.txt '_train \\('
    python benchmarks/spy_shares.py shares spy.txt 'FastDQNLoss.forward'
"""

from __future__ import annotations

import collections
import gzip
import re
import sys


def job(strategy: str, steps: int) -> None:
    import torch

    from coinbench import protocol as dqn_suite
    from torchrl_coin.training import train_dqn

    torch.set_num_threads(1)
    settings = dict(dqn_suite.job_settings("CartPole-v1", strategy, 0, steps))
    settings["eval_every"] = 0
    result = train_dqn(dqn_suite.make_config(settings))
    print("steps/s", result.steps_per_second)


def _short(frame: str) -> str:
    """``name (file.py:line)`` without the file's directories."""
    return re.sub(r"\((?:[^()]*/)?([^/()]*)\)$", r"(\1)", frame)


def shares(path: str, pattern: str, rows: int = 20) -> None:
    opener = gzip.open if path.endswith(".gz") else open
    under: collections.Counter = collections.Counter()
    total = 0
    with opener(path, "rt") as f:
        for line in f:
            stack, count = line.rstrip("\n").rsplit(" ", 1)
            frames = stack.split(";")
            for i, frame in enumerate(frames):
                if re.search(pattern, frame):
                    n = int(count)
                    total += n
                    under[_short(frames[i + 1]) if i + 1 < len(frames) else "<itself>"] += n
                    break
    print(f"{total} samples under {pattern!r}")
    for callee, n in under.most_common(rows):
        print(f"{100 * n / max(total, 1):5.1f}%  {callee}")


if __name__ == "__main__":
    if len(sys.argv) >= 2 and sys.argv[1] == "job":
        job(
            sys.argv[2] if len(sys.argv) > 2 else "dual-coin",
            int(sys.argv[3]) if len(sys.argv) > 3 else 20000,
        )
    elif len(sys.argv) >= 4 and sys.argv[1] == "shares":
        shares(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
