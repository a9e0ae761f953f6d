"""Our TorchRL DQN loop against stable-baselines3's DQN, side by side in one process.

Same task and update schedule for both: CartPole-v1, a 2x256 ReLU MLP, Adam 1e-3,
batch 32, buffer 100k, 1000 learning-free steps, one gradient step per env step
(SB3: ``train_freq=k, gradient_steps=k`` for our ``frames_per_batch=k``), a soft target update with ``tau=0.005``
after every step (SB3: ``target_update_interval=1``), torch threads 1. Runs are
interleaved (ours, SB3, ours, SB3, ...); the number is env steps / wall time of
the training call (``train_dqn`` / ``model.learn``), median over repeats.

Differences that remain (each side's defaults): SB3 uses the Huber loss and
clips gradients at norm 10, its exploration is epsilon-greedy (1 -> 0.05 over
20% of the run); ours runs dual-COIN (greedy) and, for reference, epsilon-greedy
with the same schedule.

stable-baselines3 is a benchmark-only dependency: ``pip install stable-baselines3``.

Usage::

    python benchmarks/throughput_sb3.py --steps 20000 --repeats 2 --json out.json
    python benchmarks/throughput_sb3.py --suite --steps 20000 --repeats 2 --json out.json

``--suite`` runs our side with the six-domain suite's own settings (4 frames per
batch, then 4 updates; dual-COIN with its default all-action loss) against SB3 with
``train_freq=4, gradient_steps=4``. ``--minimal-env`` adds our dual-COIN loop on a
minimal ``EnvBase`` of our own (``throughput_floor.minimal_gym_env``) in place of
TorchRL's ``GymWrapper`` + ``RewardSum``: what the env wrapper costs the loop.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import machine, write_result

warnings.filterwarnings("ignore", message="No target network updater")


def run_ours(
    env_id: str, steps: int, seed: int, strategy: str, fpb: int, suite: bool, minimal: bool = False
) -> float:
    if minimal:  # the same loop on a minimal EnvBase of our own (benchmark only)
        from unittest import mock

        from throughput_floor import minimal_gym_env

        from torchrl_coin.training import _pipeline

        def make_minimal(env_id, seed=0, **_):
            env = minimal_gym_env(env_id)
            env.set_seed(seed)
            return env

        with mock.patch.object(_pipeline, "make_env", make_minimal):
            return run_ours(env_id, steps, seed, strategy, fpb, suite)
    from torchrl_coin.training import DQNConfig, train_dqn

    if suite:  # the six-domain suite's own settings for this env and strategy, no evaluation
        from coinbench.protocol import job_settings, make_config

        settings = job_settings(env_id, strategy, seed, steps)
        settings["eval_every"] = 0
        return train_dqn(make_config(settings)).steps_per_second
    cfg = DQNConfig(
        env_id=env_id,
        strategy=strategy,
        total_steps=steps,
        seed=seed,
        batch_size=32,
        buffer_size=100_000,
        learning_starts=1000,
        lr=1e-3,
        tau=0.005,
        hidden=(256, 256),
        frames_per_batch=fpb,
        # the dual-COIN settings of the committed comparisons (the package's defaults then)
        trigger="one-shot",
        bonus_rule="reference",
        initial_fraction=None,
        terminal="closed-form",
        loss="all-action",
    )
    return train_dqn(cfg).steps_per_second


def run_sb3(env_id: str, steps: int, seed: int, train_freq: int, flush: bool = False) -> float:
    import gymnasium as gym
    from stable_baselines3 import DQN

    from torchrl_coin.training import flush_denormals

    model = DQN(
        "MlpPolicy",
        gym.make(env_id),
        learning_rate=1e-3,
        buffer_size=100_000,
        learning_starts=1000,
        batch_size=32,
        tau=0.005,
        gamma=0.99,
        train_freq=train_freq,
        gradient_steps=train_freq,
        target_update_interval=1,
        exploration_fraction=0.2,
        exploration_initial_eps=1.0,
        exploration_final_eps=0.05,
        policy_kwargs={"net_arch": [256, 256], "activation_fn": torch.nn.ReLU},
        seed=seed,
        device="cpu",
        verbose=0,
    )
    with flush_denormals(flush):  # off by default: SB3 as its users run it
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps)
        return steps / (time.perf_counter() - t0)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--frames-per-batch",
        type=int,
        default=1,
        help="ours: frames per collected batch (as many updates after each); SB3 gets "
        "train_freq = gradient_steps = this value: the same update ratio and batching",
    )
    p.add_argument(
        "--suite",
        action="store_true",
        help="ours runs the six-domain suite's settings (dqn_suite.job_settings: "
        "frames_per_batch 4, its loss per strategy), evaluation off; implies "
        "--frames-per-batch 4",
    )
    p.add_argument("--no-egreedy", action="store_true", help="skip our epsilon-greedy run")
    p.add_argument(
        "--sb3-flush-denormal",
        action="store_true",
        help="also run SB3 with float subnormals flushed to zero (what our loop does)",
    )
    p.add_argument(
        "--minimal-env",
        action="store_true",
        help="also run our dual-COIN loop on a minimal EnvBase of our own in place of "
        "TorchRL's GymWrapper + RewardSum (what the env wrapper costs; the suite keeps "
        "GymEnv)",
    )
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.suite:
        from coinbench.protocol import COMMON

        args.frames_per_batch = COMMON["frames_per_batch"]
    torch.set_num_threads(1)
    import stable_baselines3

    sides = ["ours dual-coin", "sb3"] + ([] if args.no_egreedy else ["ours egreedy"])
    if args.sb3_flush_denormal:
        sides.append("sb3 flushed")
    if args.minimal_env:
        sides.append("ours dual-coin minimal-env")
    rates: dict[str, list[float]] = {s: [] for s in sides}
    for rep in range(args.repeats):
        order = sides if rep % 2 == 0 else sides[::-1]
        for side in order:
            if side.startswith("sb3"):
                flush = side == "sb3 flushed"
                r = run_sb3(args.env, args.steps, args.seed, args.frames_per_batch, flush)
            else:
                strategy = side.split()[1]
                r = run_ours(
                    args.env,
                    args.steps,
                    args.seed,
                    strategy,
                    args.frames_per_batch,
                    args.suite,
                    minimal=side.endswith("minimal-env"),
                )
            rates[side].append(r)
            print(f"rep {rep} {side:15s} {r:7.1f} steps/s", flush=True)
    med = {s: statistics.median(v) for s, v in rates.items()}
    out = {
        "env": args.env,
        "steps": args.steps,
        "repeats": args.repeats,
        "frames_per_batch_ours": args.frames_per_batch,
        "sb3_train_freq_and_gradient_steps": args.frames_per_batch,
        "ours_suite_settings": args.suite,
        "median_steps_per_s": med,
        "ratio_ours_dual_coin_over_sb3": med["ours dual-coin"] / med["sb3"],
        "runs_steps_per_s": rates,
        "stable_baselines3": stable_baselines3.__version__,
        "machine": machine(),
        "command": "python " + " ".join(sys.argv),
    }
    # each repeat runs every side once, back to back: a per-repeat ratio compares runs
    # made minutes apart, less exposed to the VM's drift than the ratio of medians
    out["per_repeat_ratio_ours_dual_coin_over_sb3"] = [
        a / b for a, b in zip(rates["ours dual-coin"], rates["sb3"])
    ]
    out["median_per_repeat_ratio_ours_dual_coin_over_sb3"] = statistics.median(
        out["per_repeat_ratio_ours_dual_coin_over_sb3"]
    )
    if "ours egreedy" in med:
        out["ratio_ours_egreedy_over_sb3"] = med["ours egreedy"] / med["sb3"]
    if "ours dual-coin minimal-env" in med:
        out["ratio_ours_dual_coin_minimal_env_over_sb3"] = (
            med["ours dual-coin minimal-env"] / med["sb3"]
        )
    if "sb3 flushed" in med:
        out["ratio_ours_dual_coin_over_sb3_flushed"] = med["ours dual-coin"] / med["sb3 flushed"]
    for s, v in med.items():
        print(f"{s:15s} median {v:7.1f} steps/s")
    print(f"ratio ours dual-coin / sb3: {out['ratio_ours_dual_coin_over_sb3']:.3f}")
    write_result(out, args.json)


if __name__ == "__main__":
    main()
