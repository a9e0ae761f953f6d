"""How many Python-level calls the DQN loop makes per env step, and which exceptions it
raises: the recommended COIN configuration against epsilon-greedy.

Each side's ``train_dqn`` (CartPole-v1 by default) runs once under ``cProfile``: the calls
per env step (functions and builtins, as ``pstats`` counts them). With ``--exceptions``, once
more under ``sys.settrace``: every exception event, by type, file and function, the counts
per run (an exception caught where it is raised counts once; one that passes through several
frames counts in each). On a loop whose per-step costs are many small calls, the count of
calls follows the CPU time more steadily than a timer on a shared machine does.

Usage::

    python benchmarks/loop_calls.py --steps 3000 --exceptions --json out.json
"""

from __future__ import annotations

import argparse
import collections
import cProfile
import pstats
import sys
import warnings

import torch

from coinbench.provenance import code_commit, machine_line, package_root, write_json

warnings.filterwarnings("ignore", message="No target network updater")

SIDES = ("dual-coin-egreedy", "egreedy")


def _config(strategy: str, env_id: str, steps: int, seed: int):
    from torchrl_coin.training import DQNConfig

    return DQNConfig(env_id=env_id, strategy=strategy, total_steps=steps, seed=seed)


def calls_per_step(strategy: str, env_id: str, steps: int, seed: int) -> float:
    """Python-level calls per env step of one run, counted by ``cProfile``."""
    from torchrl_coin.training import train_dqn

    config = _config(strategy, env_id, steps, seed)
    profile = cProfile.Profile()
    profile.enable()
    try:
        train_dqn(config)
    finally:
        profile.disable()
    return pstats.Stats(profile).total_calls / steps


def exceptions(strategy: str, env_id: str, steps: int, seed: int) -> dict[str, int]:
    """Exception events of one run, ``"type file:function"`` -> count."""
    from torchrl_coin.training import train_dqn

    counts: collections.Counter[str] = collections.Counter()

    def local(frame, event, arg):
        if event == "exception":
            path = frame.f_code.co_filename
            for marker in ("site-packages/", "torchrl_coin/"):
                if marker in path:
                    path = ("torchrl_coin/" if marker == "torchrl_coin/" else "") + path.split(
                        marker
                    )[-1]
            counts[f"{arg[0].__name__} {path}:{frame.f_code.co_name}"] += 1
        return local

    config = _config(strategy, env_id, steps, seed)
    sys.settrace(lambda frame, event, arg: local)
    try:
        train_dqn(config)
    finally:
        sys.settrace(None)
    return dict(counts.most_common())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/loop_calls.py")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--exceptions", action="store_true", help="also count exceptions")
    parser.add_argument("--json", default=None, help="write the result here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    calls = {s: calls_per_step(s, args.env, args.steps, args.seed) for s in SIDES}
    for side, n in calls.items():
        print(f"{side}: {n:.1f} Python-level calls per env step", flush=True)
    print(f"COIN's extra calls per env step: {calls[SIDES[0]] - calls[SIDES[1]]:+.1f}")
    raised = {}
    if args.exceptions:
        raised = {s: exceptions(s, args.env, args.steps, args.seed) for s in SIDES}
        for side, counts in raised.items():
            print(f"{side}: {sum(counts.values())} exception events; the most frequent:")
            for where, n in list(counts.items())[:6]:
                print(f"  {n:7d} {where}")
    root = package_root()
    out = {
        "env": args.env,
        "steps": args.steps,
        "seed": args.seed,
        "machine": machine_line(),
        "code": code_commit("torchrl_coin", root=root),
        "package": str(root),
        "calls_per_step": calls,
        "coin_extra_calls_per_step": calls[SIDES[0]] - calls[SIDES[1]],
        "exception_events": raised,
    }
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
