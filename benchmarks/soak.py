"""Soak test of dual-COIN: a long CartPole run, killed and resumed at will.

Runs ``train_dqn`` for ``--steps`` env steps (default 1,000,000) with a checkpoint
every ``--checkpoint-every`` steps; started again after a kill, it resumes from the
last checkpoint (the run is the one an uninterrupted run would give, see
tests/test_resume.py). While it runs it appends to ``log.csv``, every
``--log-every`` env steps (at the next episode end): the process id, env step,
resident memory (RSS, MiB, from /proc/self/status), episodes, the latest return, the
offset and the COIN iterations. At the end it writes ``summary.json``: RSS at the
start and at the end of each process segment, the largest RSS, whether any return,
the offset or any network weight was NaN/inf, and the offset after each COIN
iteration.

    python benchmarks/soak.py [--steps 1000000] [--out benchmarks/results/soak]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "soak"


def rss_mib() -> float:
    """Resident set size of this process in MiB (Linux ``/proc``)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def plot_log(out: Path) -> Path:
    """``soak.png``: RSS, return, offset and COIN iterations against env steps (``log.csv``
    (rows of every process segment; a resumed segment repeats the steps after its
    checkpoint, drawn as its own line))."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with (out / "log.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    segments: dict[str, list[dict]] = {}
    for r in rows:
        segments.setdefault(r["pid"], []).append(r)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for pid, seg in segments.items():
        steps = [int(r["env_step"]) for r in seg]
        for ax, key in zip(axes, ("rss_mib", "last_return", "offset", "iterations")):
            ax.plot(steps, [float(r[key]) for r in seg], lw=1.2, label=f"process {pid}")
    labels = ("RSS (MiB)", "latest episode return", "offset B", "COIN iterations")
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("environment steps")
    fig.suptitle("Soak: dual-COIN on CartPole-v1 (continual dispersion, no guard)", fontsize=10)
    fig.tight_layout()
    path = out / "soak.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint-every", type=int, default=50_000)
    p.add_argument("--log-every", type=int, default=10_000)
    p.add_argument("--frames-per-batch", type=int, default=4)
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--plot-only", action="store_true", help="only redraw soak.png from log.csv")
    args = p.parse_args(argv)
    if args.plot_only:
        print(plot_log(Path(args.out)))
        return 0

    import torch

    from torchrl_coin.checkpoint import load_checkpoint
    from torchrl_coin.results import atomic_write
    from torchrl_coin.training import DQNConfig, config_dict, train_dqn

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = out / "soak.ckpt"
    log = out / "log.csv"
    # continual dispersion, b_dual, TorchRL's DQNLoss: the settings the soak started with
    # (the package's defaults until 2026-12-12), kept because they iterate COIN most often
    cfg = DQNConfig(
        env_id="CartPole-v1",
        strategy="dual-coin",
        total_steps=args.steps,
        seed=args.seed,
        frames_per_batch=args.frames_per_batch,
        trigger="dispersion",
        bonus_rule="paper",
        loss="dqn",
        initial_fraction=None,
        terminal="closed-form",
    )
    resume = ckpt.is_file()
    pid = os.getpid()
    fields = ["pid", "env_step", "rss_mib", "episodes", "last_return", "offset", "iterations"]
    new_log = not log.is_file()
    fh = open(log, "a", newline="")  # noqa: SIM115  (appended to from the episode callback)
    writer = csv.writer(fh)
    if new_log:
        writer.writerow(fields)
    state = {"episodes": 0, "next_log": 0, "nonfinite_returns": 0}
    coin_ref: dict = {}

    def on_start(parts: dict) -> None:  # the run's DualCOIN, read as it goes
        coin_ref["coin"] = parts["coin"]

    def on_episode(step: int, ret: float) -> None:
        state["episodes"] += 1
        if not math.isfinite(ret):
            state["nonfinite_returns"] += 1
        if step >= state["next_log"]:
            coin = coin_ref.get("coin")
            writer.writerow(
                [
                    pid,
                    step,
                    f"{rss_mib():.1f}",
                    state["episodes"],
                    ret,
                    f"{coin.offset:.6g}" if coin else "",
                    coin.iterations if coin else "",
                ]
            )
            fh.flush()
            state["next_log"] = (step // args.log_every + 1) * args.log_every

    start_rss = rss_mib()
    t0 = time.time()
    result = train_dqn(
        cfg,
        on_episode=on_episode,
        on_start=on_start,
        checkpoint_path=ckpt,
        checkpoint_every=args.checkpoint_every,
        resume=resume,
    )
    fh.close()
    end_rss = rss_mib()
    final = load_checkpoint(ckpt)
    weights_finite = all(
        bool(torch.isfinite(v).all())
        for v in final["parts"]["loss"].values()
        if isinstance(v, torch.Tensor) and v.is_floating_point()
    )
    segments = (
        json.loads((out / "segments.json").read_text()) if (out / "segments.json").is_file() else []
    )
    segments.append(
        {
            "pid": pid,
            "resumed_at": result.resumed_at,
            "resumed_exact": result.resumed_exact,
            "rss_start_mib": round(start_rss, 1),
            "rss_end_mib": round(end_rss, 1),
            "wall_s": round(time.time() - t0, 1),
            "train_wall_s": round(result.wall_time, 1),
        }
    )
    atomic_write(out / "segments.json", lambda f: f.write(json.dumps(segments, indent=1)))
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    summary = {
        "command": "python benchmarks/soak.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "config": config_dict(cfg),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
        "env_steps": cfg.total_steps,
        "episodes": len(result.episode_returns),
        "last10_mean_return": result.last_mean(10),
        "segments": segments,
        "rss_max_mib": max(float(r["rss_mib"]) for r in rows) if rows else None,
        "nonfinite_returns": sum(not math.isfinite(r) for r in result.episode_returns),
        "offset_finite": math.isfinite(result.final_offset),
        "weights_finite": weights_finite,
        "coin_iterations": result.iterations,
        "final_offset": result.final_offset,
        "coin_history": [list(h) for h in result.coin_history],
    }
    atomic_write(out / "summary.json", lambda f: f.write(json.dumps(summary, indent=1)))
    plot_log(out)
    print(json.dumps({k: v for k, v in summary.items() if k != "coin_history"}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
