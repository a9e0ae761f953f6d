"""The recommended COIN loop against epsilon-greedy at several commits of the package,
interleaved: which commit's loop is nearer epsilon-greedy's, measured in the same minutes.

Each tree (a checkout or ``git worktree`` of a commit) runs ``throughput.py``'s
``run_loop`` (this folder's, the same measuring code for every tree) in a fresh process
whose ``sys.path`` starts with that tree, so the package imported is that tree's. A repeat
runs, for every tree in turn (the order rotating per repeat), the recommended COIN loop and
epsilon-greedy back to back (which goes first alternating); the ratio of those two runs
is the repeat's ratio for the tree, so a drift of the machine's speed between repeats
does not enter it. Reported per tree: each repeat's ratio and their median, and the ratio
of the medians of steps per CPU second after warm-up.

Usage::

    python benchmarks/throughput_commits.py --tree new=. --tree old=../wt_old --repeats 6 --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

from coinbench.provenance import machine_line, write_json

HERE = os.path.dirname(os.path.abspath(__file__))

_PROGRAM = """
import json, sys
sys.path[:0] = [{tree!r}, {here!r}]
import torch
torch.set_num_threads(1)
import throughput
out = throughput.run_loop({env!r}, {strategy!r}, {steps}, {seed}, 1, True, "dqn", "recommended")
import torchrl_coin
out["package"] = torchrl_coin.__file__
print("RESULT " + json.dumps(out))
"""


def run_one(tree: str, strategy: str, env: str, steps: int, seed: int) -> dict:
    """One run of ``run_loop`` in a fresh process with ``tree``'s package."""
    program = _PROGRAM.format(
        tree=os.path.abspath(tree), here=HERE, env=env, strategy=strategy, steps=steps, seed=seed
    )
    environ = {**os.environ, "PYTHONPATH": os.path.abspath(tree)}
    done = subprocess.run(
        [sys.executable, "-c", program],
        capture_output=True,
        text=True,
        cwd="/",
        env=environ,
        check=True,
    )
    line = next(x for x in done.stdout.splitlines() if x.startswith("RESULT "))
    return json.loads(line[len("RESULT ") :])


def _commit(tree: str) -> str:
    try:
        return subprocess.run(
            ["git", "-C", tree, "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/throughput_commits.py")
    parser.add_argument("--tree", action="append", required=True, help="NAME=PATH, repeatable")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--steps", type=int, default=6000)
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    trees = dict(t.split("=", 1) for t in args.tree)
    names = list(trees)
    key = "steps_per_cpu_s_after_warmup"
    runs: dict[str, dict[str, list[float]]] = {n: {"dual-coin": [], "egreedy": []} for n in names}
    for rep in range(args.repeats):
        order = names[rep % len(names) :] + names[: rep % len(names)]
        for name in order:
            sides = ("dual-coin", "egreedy") if rep % 2 == 0 else ("egreedy", "dual-coin")
            for side in sides:
                r = run_one(trees[name], side, args.env, args.steps, args.seed)
                if not r["package"].startswith(os.path.abspath(trees[name])):
                    raise RuntimeError(f"{name}: imported {r['package']}, not the tree's package")
                runs[name][side].append(r[key])
            pair = runs[name]["dual-coin"][-1] / runs[name]["egreedy"][-1]
            print(
                f"rep {rep} {name}: dual-coin {runs[name]['dual-coin'][-1]:.1f}, egreedy "
                f"{runs[name]['egreedy'][-1]:.1f} steps per CPU s, ratio {pair:.3f}",
                flush=True,
            )
    out: dict = {
        "env": args.env,
        "steps": args.steps,
        "repeats": args.repeats,
        "metric": key,
        "machine": machine_line(),
        "trees": {n: {"path": trees[n], "commit": _commit(trees[n])} for n in names},
        "runs": runs,
        "summary": {},
    }
    for name in names:
        pairs = [a / b for a, b in zip(runs[name]["dual-coin"], runs[name]["egreedy"])]
        medians = {s: statistics.median(v) for s, v in runs[name].items()}
        out["summary"][name] = {
            "pair_ratios": pairs,
            "median_pair_ratio": statistics.median(pairs),
            "median_steps_per_cpu_s": medians,
            "ratio_of_medians": medians["dual-coin"] / medians["egreedy"],
        }
        s = out["summary"][name]
        print(
            f"{name} ({out['trees'][name]['commit']}): median ratio per repeat "
            f"{s['median_pair_ratio']:.3f}, ratio of medians {s['ratio_of_medians']:.3f}"
        )
    print(out["machine"])
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
