"""Throughput of the DQN loop: dual-COIN vs epsilon-greedy, and the cost of each piece.

In one process, same seed and update ratio, interleaved repeats:

* ``train_dqn`` with ``strategy="dual-coin"`` and with ``strategy="egreedy"`` (no
  offset); env steps/s after warm-up (measured between the first episode end after
  ``learning_starts`` and the last episode end) and the ratio COIN / egreedy;
* with ``--pieces``: milliseconds per piece (collector frame, extend, sample,
  loss forward+backward, Adam, target update), plain TorchRL path (``fast=False``)
  against the fast path, interleaved;
* with ``--strategy-pieces``: microseconds per env step of the work that differs
  between dual-COIN and epsilon-greedy (see :func:`bench_strategy_pieces`);
* with ``--lockstep``: the two loops in one process at once, taking turns of
  ``--turn-steps`` env steps, each timed by its own thread's CPU clock, so that both meet
  the same machine at every moment (:mod:`coinbench.lockstep`); thread CPU microseconds per
  env step after warm-up and their ratio, per repeat.

Usage::

    python benchmarks/throughput.py --steps 6000 --repeats 3 --json out.json
    python benchmarks/throughput.py --coin recommended --clock cpu --json out.json
    python benchmarks/throughput.py --coin recommended --lockstep --repeats 5 --json out.json
    python benchmarks/throughput.py --coin recommended --lockstep --frames-per-batch 1000 --updates-per-frame 0.1 --batch-size 128 --json out.json
    python benchmarks/throughput.py --pieces --json pieces.json
    python benchmarks/throughput.py --strategy-pieces --json strategy_pieces.json

``--updates-per-frame`` and ``--batch-size`` (with ``--lockstep`` only) set the loop's layout
for both sides: the fourth line is TorchRL's own DQN example for CartPole-v1
(``sota-implementations/dqn/config_cartpole.yaml``: 1,000 frames per batch, 100 updates of
128 after each), where the recipe's default is one frame per batch and one update of 32.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
import warnings

import torch

warnings.filterwarnings("ignore", message="No target network updater")
warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")


def machine() -> str:
    return (
        f"{os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}), no GPU, "
        "shared with other jobs; torch "
        + torch.__version__
        + f", threads=1, {platform.python_version()}"
    )


def write_result(out: dict, path: str | None) -> None:
    """Prints the machine line and writes ``out`` as JSON to ``path`` (if given)."""
    print(out["machine"])
    if path:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w") as f:
            json.dump(out, f, indent=2)


#: the dual-COIN settings the committed throughput results ran with (the package's
#: defaults then): one-shot, the reference bonus, the closed-form terminal, no scaled start
_MEASURED_COIN = dict(
    trigger="one-shot", bonus_rule="reference", initial_fraction=None, terminal="closed-form"
)


#: ``--coin recommended``: the package's defaults (``DQNConfig()``'s strategy, offset and
#: controller: epsilon-greedy acting plus the optimistic offset), nothing pinned;
#: ``--coin egreedy``: the check of the instrument, epsilon-greedy on both sides (two
#: identical loops: how far from 1 their ratio comes out)
COIN_CONFIGS = {
    "committed": ("dual-coin", _MEASURED_COIN),
    "egreedy": ("egreedy", {}),
    "recommended": ("dual-coin-egreedy", {}),
}


def run_loop(
    env_id: str,
    strategy: str,
    steps: int,
    seed: int,
    fpb: int,
    fast: bool,
    loss: str = "dqn",
    coin: str = "committed",
) -> dict:
    from torchrl_coin.training import DQNConfig, train_dqn

    name, pinned = COIN_CONFIGS[coin]
    is_coin = strategy == "dual-coin"
    cfg = DQNConfig(
        env_id=env_id,
        strategy=name if is_coin else strategy,
        total_steps=steps,
        seed=seed,
        frames_per_batch=fpb,
        fast=fast,
        loss=loss,
        **(pinned if is_coin or coin == "committed" else {}),
    )
    marks: list[tuple[int, float, float]] = []
    res = train_dqn(
        cfg,
        on_episode=lambda step, ret: marks.append((step, time.perf_counter(), time.process_time())),
    )
    after = [m for m in marks if m[0] > cfg.learning_starts]
    if len(after) >= 2 and after[-1][0] - after[0][0] >= steps // 4:
        rate = (after[-1][0] - after[0][0]) / (after[-1][1] - after[0][1])
        # CPU time of this process: immune to other jobs and to the VM's steal time
        cpu_rate = (after[-1][0] - after[0][0]) / (after[-1][2] - after[0][2])
    else:  # few episode ends (MountainCar): whole-run rate
        rate = cpu_rate = float("nan")
    return {
        "strategy": strategy,
        "steps_per_s_after_warmup": rate,
        "steps_per_cpu_s_after_warmup": cpu_rate,
        "steps_per_s_whole_run": res.steps_per_second,
        "wall_s": res.wall_time,
        "episodes": len(res.episode_returns),
        "iterations": res.iterations,
    }


def _run_loop_fresh(*run_args) -> dict:
    """``run_loop`` in a new process (spawned, one at a time): no heap or caches left
    over from the previous run of the comparison."""
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(
        max_workers=1, mp_context=mp.get_context("spawn"), max_tasks_per_child=1
    ) as pool:
        return pool.submit(_fresh_worker, run_args).result()


def _fresh_worker(run_args) -> dict:
    torch.set_num_threads(1)
    warnings.filterwarnings("ignore", message="No target network updater")
    return run_loop(*run_args)


def bench_strategies(args) -> dict:
    sides = ["dual-coin", "egreedy"] if not args.plain_vs_fast else ["dual-coin", "plain"]
    runs: dict[str, list[dict]] = {s: [] for s in sides}
    loop = _run_loop_fresh if args.fresh_process else run_loop
    for rep in range(args.repeats):
        order = sides if rep % 2 == 0 else sides[::-1]
        for strategy in order:
            if strategy == "plain":  # the plain TorchRL pipeline, dual-COIN, fpb=1
                r = loop(
                    args.env, "dual-coin", args.steps, args.seed, 1, False, args.loss, args.coin
                )
            else:
                r = loop(
                    args.env,
                    strategy,
                    args.steps,
                    args.seed,
                    args.frames_per_batch,
                    True,
                    args.loss,
                    args.coin,
                )
            runs[strategy].append(r)
            print(
                f"rep {rep} {strategy:9s} after warm-up {r['steps_per_s_after_warmup']:.1f} "
                f"steps/s ({r['steps_per_cpu_s_after_warmup']:.1f} per CPU s), "
                f"whole run {r['steps_per_s_whole_run']:.1f} steps/s",
                flush=True,
            )
    key = "steps_per_cpu_s_after_warmup" if args.clock == "cpu" else "steps_per_s_after_warmup"
    if any(r[key] != r[key] for rs in runs.values() for r in rs):
        key = "steps_per_s_whole_run"
    med = {s: statistics.median(r[key] for r in rs) for s, rs in runs.items()}
    other = sides[1]
    ratio_name = "ratio_coin_over_egreedy" if other == "egreedy" else "ratio_fast_over_plain"
    # each repeat's two runs ran back to back: their ratio is immune to a drift of the
    # machine's speed between repeats
    pairs = [a[key] / b[key] for a, b in zip(runs["dual-coin"], runs[other])]
    out = {
        "env": args.env,
        "steps": args.steps,
        "frames_per_batch": args.frames_per_batch,
        "fresh_process": args.fresh_process,
        "loss": args.loss,
        "coin": args.coin,
        "coin_strategy": COIN_CONFIGS[args.coin][0],
        "metric": key,
        "median_steps_per_s": med,
        ratio_name: med["dual-coin"] / med[other],
        "pair_ratios": pairs,
        "median_pair_ratio": statistics.median(pairs),
        "runs": runs,
    }
    print(
        f"{args.env}: dual-coin {med['dual-coin']:.1f} steps/s, {other} {med[other]:.1f} "
        f"steps/s, {ratio_name} {out[ratio_name]:.3f} ({key}, median of {args.repeats}); "
        f"per repeat {', '.join(f'{r:.3f}' for r in pairs)}, median {out['median_pair_ratio']:.3f}"
    )
    return out


def bench_lockstep(args) -> dict:
    """``--lockstep``: the COIN loop and epsilon-greedy's in one process, taking turns of
    ``--turn-steps`` env steps (:func:`coinbench.lockstep.lockstep`), ``--repeats`` times;
    CPU microseconds per env step after the warm-up of each, and their ratio per repeat."""
    from coinbench.lockstep import lockstep
    from torchrl_coin.training import DQNConfig

    name, pinned = COIN_CONFIGS[args.coin]
    common = {
        "env_id": args.env,
        "total_steps": args.steps,
        "seed": args.seed,
        "frames_per_batch": args.frames_per_batch,
        "loss": args.loss,
    }
    layout = {"updates_per_frame": args.updates_per_frame, "batch_size": args.batch_size}
    common.update({k: v for k, v in layout.items() if v is not None})
    configs = {
        "dual-coin": DQNConfig(strategy=name, **common, **pinned),
        "egreedy": DQNConfig(
            strategy="egreedy", **common, **(pinned if args.coin == "committed" else {})
        ),
    }
    runs: dict[str, list[dict]] = {s: [] for s in configs}
    ratios = []
    for rep in range(args.repeats):
        # the first turn alternates between the sides
        order = list(configs) if rep % 2 == 0 else list(configs)[::-1]
        out = lockstep({s: configs[s] for s in order}, turn_steps=args.turn_steps)
        for s in configs:
            runs[s].append(out[s])
        ratio = out["egreedy"]["us_per_step_after"] / out["dual-coin"]["us_per_step_after"]
        ratios.append(ratio)
        print(
            f"rep {rep}: dual-coin {out['dual-coin']['us_per_step_after']:.1f} us/step, "
            f"egreedy {out['egreedy']['us_per_step_after']:.1f} us/step, ratio {ratio:.3f}",
            flush=True,
        )
    out = {
        "env": args.env,
        "steps": args.steps,
        "frames_per_batch": args.frames_per_batch,
        "updates_per_frame": configs["egreedy"].updates_per_frame,
        "batch_size": configs["egreedy"].batch_size,
        "loss": args.loss,
        "coin": args.coin,
        "coin_strategy": name,
        "lockstep": True,
        "turn_steps": args.turn_steps,
        "metric": "thread CPU us per env step after learning_starts, the two loops in lockstep",
        "ratios_coin_over_egreedy": ratios,
        "median_ratio": statistics.median(ratios),
        "runs": runs,
    }
    print(
        f"{args.env}: steps per CPU second, dual-coin over epsilon-greedy in lockstep: per "
        f"repeat {', '.join(f'{r:.3f}' for r in ratios)}, median {out['median_ratio']:.3f}"
    )
    return out


def bench_pieces(args) -> dict:
    """ms per piece, plain TorchRL path vs fast path, interleaved (CartPole, 2x256, batch 32)."""
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.envs.utils import ExplorationType
    from torchrl.objectives import DQNLoss

    from torchrl_coin import RewardOffset
    from torchrl_coin.training import PolyakUpdate, make_env, make_q_network
    from torchrl_coin.training._fast import FAST_COLLECTOR_KWARGS as _FAST_COLLECTOR_KWARGS
    from torchrl_coin.training._fast import (
        LeafwiseTensorStorage,
        lean_greedy_policy,
        skip_private_key_filter,
    )
    from torchrl_coin.training._fast import import_pandas_once as _import_pandas_once
    from torchrl_coin.training.buffer import stored_keys as _stored_keys
    from torchrl_coin.training.envs import _env_kwargs

    torch.set_num_threads(1)
    torch.manual_seed(0)
    _import_pandas_once()
    sides = {}
    for name, fast in (("plain", False), ("fast", True)):
        # each side as train_dqn builds it (fast: integer actions, no StepCounter, lean policy)
        env = make_env(args.env, 0, **_env_kwargs(fast))
        qnet = make_q_network(env)
        offset = RewardOffset(0.1, terminal="closed-form", gamma=0.99)
        loss = DQNLoss(qnet, action_space=env.action_spec)
        loss.make_value_estimator(gamma=0.99)
        optim = torch.optim.Adam(loss.parameters(), lr=1e-3, fused=fast)
        coll = Collector(
            env,
            (lean_greedy_policy(qnet) if fast else None) or qnet,
            frames_per_batch=1,
            total_frames=-1,
            auto_register_policy_transforms=False,
            exploration_type=ExplorationType.RANDOM,
            **(_FAST_COLLECTOR_KWARGS if fast else {}),
        )
        if fast:
            skip_private_key_filter(coll, env)
        keys = _stored_keys(loss, offset) if fast else None
        storage = (LeafwiseTensorStorage if fast else LazyTensorStorage)(100_000)
        rb = ReplayBuffer(storage=storage, transform=offset)
        it = iter(coll)
        for _ in range(500):
            b = next(it).reshape(-1)
            rb.extend(b if keys is None else b.select(*keys))
        sides[name] = dict(
            it=it, rb=rb, loss=loss, optim=optim, upd=PolyakUpdate(loss, tau=0.005), keys=keys
        )

    def pieces(s):
        def extend():
            b = next(s["it"]).reshape(-1)
            s["rb"].extend(b if s["keys"] is None else b.select(*s["keys"]))

        def update():
            sample = s["rb"].sample(32)
            out = s["loss"](sample)
            s["optim"].zero_grad(set_to_none=True)
            out["loss"].backward()
            s["optim"].step()
            s["upd"].step()

        sample = s["rb"].sample(32)

        def fwd_bwd():
            out = s["loss"](sample.clone(False))
            s["optim"].zero_grad(set_to_none=True)
            out["loss"].backward()

        return {
            "collector frame (env + policy)": lambda: next(s["it"]),
            "collector frame + rb.extend": extend,
            "rb.sample(32) with RewardOffset": lambda: s["rb"].sample(32),
            "loss forward": lambda: s["loss"](sample.clone(False)),
            "loss forward + backward": fwd_bwd,
            "Adam step": s["optim"].step,
            "target update (polyak)": s["upd"].step,
            "one full update (sample..polyak)": update,
        }

    fns = {name: pieces(s) for name, s in sides.items()}
    times: dict[str, dict[str, list[float]]] = {n: {} for n in fns}
    for _ in range(args.repeats):
        for piece in fns["plain"]:
            for name in ("plain", "fast"):
                f = fns[name][piece]
                t0 = time.perf_counter()
                for _ in range(args.piece_iters):
                    f()
                times[name].setdefault(piece, []).append(
                    (time.perf_counter() - t0) / args.piece_iters * 1e3
                )
    table = {piece: {n: statistics.median(times[n][piece]) for n in fns} for piece in fns["plain"]}
    print(f"{'piece':36s} {'plain ms':>9s} {'fast ms':>9s}")
    for piece, v in table.items():
        print(f"{piece:36s} {v['plain']:9.3f} {v['fast']:9.3f}")
    return {"env": args.env, "ms_per_piece_median": table, "repeats": args.repeats}


def bench_strategy_pieces(args) -> dict:
    """us per env step of the work that differs between dual-COIN and epsilon-greedy.

    Both sides are the parts ``train_dqn`` builds (taken from a short run of each
    through ``on_start``), timed interleaved on the same inputs:

    * dual-COIN: ``DualCOIN.observe`` of a one-frame batch + ``DualCOIN.step()`` (per
      frame), and ``rb.sample(32)`` with ``RewardOffset`` minus the same sample without
      it (per update); acting is the lean greedy module;
    * epsilon-greedy: its acting policy (greedy module + ``EGreedyModule``) minus the
      greedy module alone, and ``EGreedyModule.step`` (per frame).

    With one update per frame, COIN's extra cost per env step is
    ``coin_per_step - egreedy_per_step``; with the loop's own time per step ``T``
    (measured by the whole-loop mode) the expected steps/s ratio is
    ``T / (T + coin - egreedy)``.
    """
    from tensordict import TensorDict

    from torchrl_coin.training import DQNConfig, train_dqn

    torch.set_num_threads(1)
    parts = {}
    for strategy in ("dual-coin", "egreedy"):
        got = {}
        train_dqn(
            DQNConfig(env_id=args.env, strategy=strategy, total_steps=2000, seed=args.seed),
            on_start=got.update,
        )
        parts[strategy] = got
    coin = parts["dual-coin"]["coin"]
    rb_coin = parts["dual-coin"]["replay_buffer"]
    greedy = parts["dual-coin"]["policy"]  # the lean greedy module
    eg_policy = parts["egreedy"]["policy"]  # greedy module + EGreedyModule
    explore = eg_policy[-1]
    obs_dim = rb_coin.storage[0]["observation"].shape[-1]
    obs = TensorDict({"observation": torch.randn(1, obs_dim)}, batch_size=[1])
    frame = TensorDict(
        {
            "next": {
                "reward": torch.ones(1, 1),
                "done": torch.zeros(1, 1, dtype=torch.bool),
                "terminated": torch.zeros(1, 1, dtype=torch.bool),
                "episode_reward": torch.full((1, 1), 12.0),
            }
        },
        batch_size=[1],
    )
    transform = rb_coin._transform

    def sample_without_offset():
        rb_coin._transform = None
        try:
            return rb_coin.sample(32)
        finally:
            rb_coin._transform = transform

    def coin_step():
        coin.observe(frame)
        coin.step()

    fns = {
        "dual-coin: observe + step (per frame)": coin_step,
        "dual-coin: rb.sample(32) with RewardOffset": lambda: rb_coin.sample(32),
        "dual-coin: rb.sample(32) without it": sample_without_offset,
        "greedy acting module": lambda: greedy(obs.clone(False)),
        "egreedy: acting policy (greedy + EGreedyModule)": lambda: eg_policy(obs.clone(False)),
        "egreedy: EGreedyModule.step (per frame)": lambda: explore.step(1),
    }
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(args.repeats):
        for name, f in fns.items():
            t0 = time.perf_counter()
            for _ in range(args.piece_iters):
                f()
            times[name].append((time.perf_counter() - t0) / args.piece_iters * 1e6)
    us = {k: statistics.median(v) for k, v in times.items()}
    coin_extra = (
        us["dual-coin: observe + step (per frame)"]
        + us["dual-coin: rb.sample(32) with RewardOffset"]
        - us["dual-coin: rb.sample(32) without it"]
    )
    eg_extra = (
        us["egreedy: acting policy (greedy + EGreedyModule)"]
        - us["greedy acting module"]
        + us["egreedy: EGreedyModule.step (per frame)"]
    )
    for k, v in us.items():
        print(f"{k:50s} {v:9.1f} us")
    print(f"{'COIN extra per env step':50s} {coin_extra:9.1f} us")
    print(f"{'epsilon-greedy extra per env step':50s} {eg_extra:9.1f} us")
    return {
        "env": args.env,
        "us_per_call_median": us,
        "coin_extra_us_per_step": coin_extra,
        "egreedy_extra_us_per_step": eg_extra,
        "repeats": args.repeats,
        "iters": args.piece_iters,
    }


def main(argv=None) -> None:
    from coinbench.lockstep import add_lockstep_options

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--steps", type=int, default=6000, help="env steps per run (1000 warm-up)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames-per-batch", type=int, default=1)
    p.add_argument(
        "--updates-per-frame",
        type=float,
        default=None,
        help="with --lockstep: updates per collected frame, both sides (default: the recipe's, 1)",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="with --lockstep: the minibatch size, both sides (default: the recipe's, 32)",
    )
    p.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="rate per wall second, or per CPU second of the process (robust on a shared VM)",
    )
    p.add_argument(
        "--loss",
        default="dqn",
        choices=("dqn", "all-action", "auto"),
        help="the loss of both sides (default dqn: the same loss, so the ratio is COIN's own "
        "cost; 'auto' is train_dqn's default, all-action for dual-COIN only)",
    )
    p.add_argument(
        "--fresh-process",
        action="store_true",
        help="each whole-loop run in its own spawned process (no state left by the previous run)",
    )
    p.add_argument(
        "--coin",
        choices=sorted(COIN_CONFIGS),
        default="committed",
        help="the COIN side: 'committed' (greedy dual-COIN with the settings of the committed "
        "results) or 'recommended' (the package's defaults: epsilon-greedy acting plus the "
        "optimistic offset, DQNConfig's strategy 'dual-coin-egreedy')",
    )
    add_lockstep_options(p, "both loops")
    p.add_argument("--pieces", action="store_true", help="time the pieces instead")
    p.add_argument(
        "--strategy-pieces",
        action="store_true",
        help="time the per-step work that differs between dual-COIN and epsilon-greedy",
    )
    p.add_argument(
        "--plain-vs-fast",
        action="store_true",
        help="dual-coin: fast path (--frames-per-batch) vs the plain TorchRL path (fast=False)",
    )
    p.add_argument("--piece-iters", type=int, default=300)
    p.add_argument("--json", default=None, help="write the results here")
    args = p.parse_args(argv)
    if not args.lockstep and (args.updates_per_frame is not None or args.batch_size is not None):
        p.error("--updates-per-frame and --batch-size are options of --lockstep")
    torch.set_num_threads(1)
    if args.strategy_pieces:
        out = bench_strategy_pieces(args)
    elif args.pieces:
        out = bench_pieces(args)
    elif args.lockstep:
        out = bench_lockstep(args)
    else:
        out = bench_strategies(args)
    out["machine"] = machine()
    out["command"] = "python " + " ".join(sys.argv)
    from coinbench.provenance import code_commit, package_root

    root = package_root()
    out["code"] = code_commit("torchrl_coin", root=root)
    out["package"] = str(root)
    out["benchmark_code"] = code_commit("benchmarks/throughput.py", "benchmarks/coinbench")
    write_result(out, args.json)


if __name__ == "__main__":
    main()
