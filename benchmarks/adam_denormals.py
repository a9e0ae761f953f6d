"""Adam's subnormal moments in a DQN run: the step's cost with and without flush-to-zero.

Runs the six-domain suite's CartPole-v1 dual-COIN job (``dqn_suite.job_settings``,
evaluation off) twice, each in a fresh process: once as ``train_dqn`` runs it (float
subnormals flushed to zero during the run) and once with flushing disabled. Times
every ``Adam.step`` and reports its median per eighth of the run, counts the Adam
state entries that are subnormal at the end, and hashes the trained parameters and
the episode returns, so the two runs can be compared bit for bit.

Usage::

    python benchmarks/adam_denormals.py --steps 12000 --json out.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
import warnings

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import machine, write_result

warnings.filterwarnings("ignore", category=UserWarning)


def one_run(steps: int, flush: bool, env_id: str, seed: int) -> dict:
    """The measured run (in this process)."""
    import contextlib

    import torch

    from coinbench.protocol import job_settings, make_config
    from torchrl_coin.training import dqn as dqn_module
    from torchrl_coin.training import train_dqn

    base = torch.optim.Adam
    times: list[float] = []
    made: list[torch.optim.Optimizer] = []

    class TimedAdam(base):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

        def step(self, *args, **kwargs):
            t0 = time.perf_counter()
            out = super().step(*args, **kwargs)
            times.append(time.perf_counter() - t0)
            return out

    torch.optim.Adam = TimedAdam
    if not flush:  # the loop's flush_denormals made a no-op
        dqn_module.flush_denormals = lambda enabled=True: contextlib.nullcontext(False)
    settings = job_settings(env_id, "dual-coin", seed, steps)
    settings["eval_every"] = 0
    parts: dict = {}
    result = train_dqn(make_config(settings), on_start=parts.update)
    tiny = torch.finfo(torch.float32).tiny
    subnormal = total = 0
    for state in made[0].state.values():
        for key in ("exp_avg", "exp_avg_sq"):
            x = state[key]
            subnormal += int(((x != 0) & (x.abs() < tiny)).sum())
            total += x.numel()
    h = hashlib.sha256()
    for p in parts["loss"].parameters():
        h.update(p.detach().numpy().tobytes())
    eighth = max(1, len(times) // 8)
    return {
        "flush": flush,
        "steps_per_s": result.steps_per_second,
        "adam_median_us_per_eighth": [
            statistics.median(times[i : i + eighth]) * 1e6 for i in range(0, len(times), eighth)
        ],
        "adam_updates": len(times),
        "subnormal_adam_state_entries": subnormal,
        "adam_state_entries": total,
        "parameters_sha256": h.hexdigest(),
        "returns_sha256": hashlib.sha256(repr(result.episode_returns).encode()).hexdigest(),
        "episodes": len(result.episode_returns),
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--steps", type=int, default=12_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None)
    p.add_argument("--_child", choices=["flush", "no-flush"], help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args._child:
        out = one_run(args.steps, args._child == "flush", args.env, args.seed)
        print("RESULT " + json.dumps(out))
        return
    runs = []
    for mode in ("no-flush", "flush"):
        cmd = [sys.executable, __file__, "--_child", mode, "--steps", str(args.steps)]
        cmd += ["--env", args.env, "--seed", str(args.seed)]
        text = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        run = json.loads(text.split("RESULT ", 1)[1])
        runs.append(run)
        medians = ", ".join(f"{x:.0f}" for x in run["adam_median_us_per_eighth"])
        print(
            f"{mode:8s}: {run['steps_per_s']:.1f} steps/s; Adam step median per eighth (us): "
            f"{medians}; subnormal state {run['subnormal_adam_state_entries']}/"
            f"{run['adam_state_entries']}",
            flush=True,
        )
    same = (
        runs[0]["parameters_sha256"] == runs[1]["parameters_sha256"]
        and runs[0]["returns_sha256"] == runs[1]["returns_sha256"]
    )
    print(f"parameters and returns identical: {same}")
    out = {
        "env": args.env,
        "steps": args.steps,
        "runs": runs,
        "identical": same,
        "machine": machine(),
        "command": "python " + " ".join(sys.argv),
    }
    write_result(out, args.json)


if __name__ == "__main__":
    main()
