"""Instructions and simulated cache misses per env step of the recipe's loop: recommended
COIN against epsilon-greedy, counted by Valgrind's cachegrind.

A machine whose speed drifts moves every timing, but not the instructions a loop executes:
each side's ``train_dqn`` (CartPole-v1, seed 3, the recipe's defaults otherwise) runs
under ``valgrind --tool=cachegrind --cache-sim=yes`` twice, for ``--short`` and ``--long``
env steps (both past the 1,000 learning-free steps), and the difference of the two counts
over the steps between them is what one learning step costs: instructions (``Ir``),
first-level instruction and data cache misses and last-level misses (reads and writes
together), in cachegrind's simulated caches. Against the
ratio of steps per CPU second (``throughput.py --lockstep``) it says how much of COIN's cost
is work and how much is the same work run slower. The runs take about 25 minutes on 2
cores (two at a time, one per CPU).

Usage::

    python benchmarks/instruction_counts.py --short 1200 --long 2200 --json out.json
    python benchmarks/instruction_counts.py --short 1200 --long 2200 --keep cg/ --json out.json

With ``--keep``, which functions the difference is in: ``cg_diff cg/cg.<side>.1200
cg/cg.<side>.2200 > <side>.diff`` for each side, ``cg_diff egreedy.diff
dual-coin-egreedy.diff > arms.diff``, ``cg_annotate arms.diff``.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from coinbench.provenance import code_commit, machine_line, package_root, write_json

SIDES = ("dual-coin-egreedy", "egreedy")
#: the cachegrind totals read from its summary lines
EVENTS = {
    "I   refs": "instructions",
    "I1  misses": "I1 misses",
    "D1  misses": "D1 misses",
    "LL misses": "LL misses",
}

RUN = (
    "import sys, warnings; warnings.filterwarnings('ignore'); "
    "from torchrl_coin.training import DQNConfig, train_dqn; "
    "train_dqn(DQNConfig(strategy=sys.argv[1], total_steps=int(sys.argv[2]), seed=3))"
)


def totals(log: str) -> dict[str, int]:
    """The totals of a cachegrind summary (its ``==pid== I   refs: 1,234`` lines)."""
    out = {}
    for line in log.splitlines():
        for event, name in EVENTS.items():
            m = re.search(re.escape(event) + r":\s+([\d,]+)", line)
            if m:
                out[name] = int(m.group(1).replace(",", ""))
    return out


def count(side: str, steps: int, cpu: int | None, out_dir: Path) -> subprocess.Popen:
    """Starts one cachegrind run of the recipe (pinned to ``cpu`` where given)."""
    if shutil.which("valgrind") is None:
        raise SystemExit(
            "instruction_counts.py needs Valgrind (cachegrind): install it, e.g. "
            "`apt-get install valgrind`, and run again."
        )
    cmd = [
        "valgrind",
        "--tool=cachegrind",
        "--cache-sim=yes",
        f"--cachegrind-out-file={out_dir / f'cg.{side}.{steps}'}",
        sys.executable,
        "-c",
        RUN,
        side,
        str(steps),
    ]
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        cmd = ["taskset", "-c", str(cpu), *cmd]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    p.add_argument("--short", type=int, default=1200)
    p.add_argument("--long", type=int, default=2200)
    p.add_argument("--json", default=None)
    p.add_argument(
        "--keep",
        default=None,
        help="keep cachegrind's output files here (cg.<side>.<steps>: per-function counts "
        "for cg_diff and cg_annotate)",
    )
    args = p.parse_args(argv)
    if not args.long > args.short >= 1000:
        p.error("--long must exceed --short, and --short be at least 1000 (the warm-up)")
    runs: dict[str, dict[int, dict[str, int]]] = {side: {} for side in SIDES}
    cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(args.keep or tmp)
        where.mkdir(parents=True, exist_ok=True)
        for steps in (args.short, args.long):
            procs = {
                side: count(side, steps, cpus[i % len(cpus)] if cpus else None, where)
                for i, side in enumerate(SIDES)
            }
            for side, proc in procs.items():
                log, _ = proc.communicate()
                if proc.returncode != 0:
                    raise SystemExit(f"cachegrind run {side} {steps} failed:\n{log[-2000:]}")
                runs[side][steps] = totals(log)
    span = args.long - args.short
    per_step = {
        side: {
            k: (runs[side][args.long][k] - runs[side][args.short][k]) / span
            for k in EVENTS.values()
        }
        for side in SIDES
    }
    coin, egreedy = (per_step[s] for s in SIDES)
    print(f"per learning env step ({span} steps between the two runs of each side):")
    print(f"  {'':14s} {'COIN':>12s} {'egreedy':>12s} {'COIN/egreedy':>13s}")
    for k in EVENTS.values():
        print(f"  {k:14s} {coin[k]:12.0f} {egreedy[k]:12.0f} {coin[k] / egreedy[k]:13.4f}")
    if args.json:
        write_json(
            args.json,
            {
                "env": "CartPole-v1",
                "short": args.short,
                "long": args.long,
                "totals": {s: {str(n): v for n, v in r.items()} for s, r in runs.items()},
                "per_learning_step": per_step,
                "coin_over_egreedy": {k: coin[k] / egreedy[k] for k in EVENTS.values()},
                "machine": machine_line(),
                "command": " ".join(
                    ["python", "benchmarks/instruction_counts.py", *(argv or sys.argv[1:])]
                ),
                "code": code_commit("torchrl_coin", "benchmarks/instruction_counts.py"),
                "package": str(package_root()),
            },
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
