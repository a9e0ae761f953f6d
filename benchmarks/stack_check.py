"""Does a change of the recipe's DQN stack change what the agents learn?

Runs the recipe (:func:`torchrl_coin.training.train_dqn`) with the six-domain suite's
settings on a few envs, strategies and seeds, once per checkout of the package, and compares
the checkouts per (env, strategy): the difference of the mean AUC and of the mean final
return (the last 10 training episodes), with a 95% bootstrap CI. The package is imported
from ``PYTHONPATH``, so the same script runs against any commit::

    PYTHONPATH=/path/to/old-checkout python benchmarks/stack_check.py run --label old --out DIR
    PYTHONPATH=/path/to/new-checkout python benchmarks/stack_check.py run --label new --out DIR
    python benchmarks/stack_check.py summary DIR --base old --new new

Each run writes ``DIR/<label>/<env>__<strategy>__<seed>.json`` as it finishes (a rerun
skips finished runs), with the commit of the checkout that made it.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from coinbench.protocol import COMMON, ENVS, EVALS_PER_RUN
from coinbench.provenance import code_commit
from coinbench.stats import area_under_curve, bootstrap_diff_ci

DEFAULT_ENVS = ["CartPole-v1", "MiniGrid-Empty-Random-6x6-v0"]
#: the recipe's defaults (``DQNConfig()``'s strategy) and epsilon-greedy
DEFAULT_STRATEGIES = ["dual-coin-egreedy", "egreedy"]
#: seeds no selection or confirmation uses
DEFAULT_SEEDS = [20, 21, 22, 23, 24]
LAST_EPISODES = 10


def _commit_of(module_file: str) -> dict[str, Any]:
    """The commit of the checkout the package was imported from (not this script's)."""
    root = Path(module_file).resolve().parents[1]
    return {**code_commit("torchrl_coin", root=root), "package_root": str(root)}


def run_one(
    env_id: str, strategy: str, seed: int, total_steps: int | None = None
) -> dict[str, Any]:
    import torch
    import torchrl

    import torchrl_coin
    from torchrl_coin.training import DQNConfig, train_dqn

    budget = total_steps or ENVS[env_id]["budget"]
    fpb = COMMON["frames_per_batch"]
    config = DQNConfig(
        env_id=env_id,
        strategy=strategy,
        total_steps=budget,
        seed=seed,
        loss="dqn",
        eval_every=(budget // EVALS_PER_RUN) // fpb * fpb,
        **COMMON,
    )
    t0 = time.time()
    result = train_dqn(config)
    return dict(
        env_id=env_id,
        strategy=strategy,
        seed=seed,
        total_steps=budget,
        steps=list(result.episode_steps),
        returns=list(result.episode_returns),
        eval_steps=list(result.eval_steps),
        eval_returns=list(result.eval_returns),
        iterations=result.iterations,
        final_offset=result.final_offset,
        wall_s=time.time() - t0,
        **_commit_of(torchrl_coin.__file__),
        torch=torch.__version__,
        torchrl=torchrl.__version__,
        python=platform.python_version(),
    )


def cmd_run(args: argparse.Namespace) -> None:
    out = Path(args.out) / args.label
    out.mkdir(parents=True, exist_ok=True)
    for env_id in args.envs:
        if env_id not in ENVS:
            raise SystemExit(f"stack_check: unknown env {env_id!r}; known: {sorted(ENVS)}")
    for seed in args.seeds:
        for env_id in args.envs:
            for strategy in args.strategies:
                path = out / f"{env_id}__{strategy}__{seed}.json"
                if path.exists():
                    continue
                r = run_one(env_id, strategy, seed, args.total_steps)
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps(r))
                tmp.replace(path)
                print(
                    f"{args.label} {env_id} {strategy} seed {seed}: "
                    f"AUC {scores(r)['auc']:.2f} final {scores(r)['final']:.2f} "
                    f"commit {r['commit'][:7] if r['commit'] else None} {r['wall_s']:.0f}s",
                    flush=True,
                )


def scores(r: dict[str, Any]) -> dict[str, float]:
    rets = r["returns"]
    last = rets[-LAST_EPISODES:]
    return {
        "auc": area_under_curve(r["steps"], rets, r["total_steps"]),
        "final": sum(last) / len(last) if last else math.nan,
    }


def cmd_summary(args: argparse.Namespace) -> None:
    root = Path(args.dir)

    def load(label: str) -> dict[tuple[str, str], dict[int, dict[str, Any]]]:
        cells: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
        for f in sorted((root / label).glob("*.json")):
            r = json.loads(f.read_text())
            cells.setdefault((r["env_id"], r["strategy"]), {})[r["seed"]] = r
        return cells

    base, new = load(args.base), load(args.new)
    commits = {
        lab: sorted({str(r["commit"]) for c in cells.values() for r in c.values()})
        for lab, cells in ((args.base, base), (args.new, new))
    }
    lines = [
        f"# Stack check: {args.new} against {args.base}",
        "",
        f"Commits: {args.base} {', '.join(c[:7] for c in commits[args.base])}; "
        f"{args.new} {', '.join(c[:7] for c in commits[args.new])}.",
        "",
        "| env | strategy | seeds | metric | " + args.base + " mean | " + args.new + " mean | "
        "difference [95% CI] | CI contains 0 | identical runs |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for cell in sorted(set(base) & set(new)):
        seeds = sorted(set(base[cell]) & set(new[cell]))
        if not seeds:
            continue
        for metric in ("auc", "final"):
            a = [scores(new[cell][s])[metric] for s in seeds]
            b = [scores(base[cell][s])[metric] for s in seeds]
            est, lo, hi = bootstrap_diff_ci(a, b)
            same = sum(
                new[cell][s]["returns"] == base[cell][s]["returns"]
                and new[cell][s]["steps"] == base[cell][s]["steps"]
                for s in seeds
            )
            lines.append(
                f"| {cell[0]} | {cell[1]} | {','.join(map(str, seeds))} | {metric} | "
                f"{sum(b) / len(b):.2f} | {sum(a) / len(a):.2f} | "
                f"{est:+.2f} [{lo:+.2f}, {hi:+.2f}] | {'yes' if lo <= 0 <= hi else 'no'} | {same}/{len(seeds)} |"
            )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.write:
        (root / "summary.md").write_text(text)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python benchmarks/stack_check.py", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run (or resume) one checkout's runs")
    r.add_argument("--label", required=True, help="the checkout's name in DIR (e.g. old, new)")
    r.add_argument("--out", required=True)
    r.add_argument("--envs", nargs="+", default=DEFAULT_ENVS)
    r.add_argument("--strategies", nargs="+", default=DEFAULT_STRATEGIES)
    r.add_argument("--seeds", nargs="+", type=int, default=DEFAULT_SEEDS)
    r.add_argument("--total-steps", type=int, default=None, help="override the budget (smoke)")
    s = sub.add_parser("summary", help="compare two checkouts' runs")
    s.add_argument("dir")
    s.add_argument("--base", default="old")
    s.add_argument("--new", default="new")
    s.add_argument("--write", action="store_true", help="also write DIR/summary.md")
    args = p.parse_args(argv)
    cmd_run(args) if args.cmd == "run" else cmd_summary(args)


if __name__ == "__main__":
    main()
