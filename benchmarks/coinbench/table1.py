"""Table 1 of the COIN paper, measured: who keeps visiting every (s, a) pair, who tracks visits.

Run ``python benchmarks/table1.py [--out DIR] [--quick]`` from a checkout of the repository.

Setup (fixed before the first run): the non-stationary bridge, H = 7, deterministic,
the layout switching after each copy's 4,000th episode (window-aligned), 10,000
episodes, 5 seeds, the six strategies and settings of the bridge benchmark
(COIN: a b addition every 2,000 episodes; :mod:`coinbench.bridge`). A visit counter *outside the agents*
(the ``on_step`` hook of ``run_group``) counts, per copy and per window of 2,000
episodes, how often each (state, action) pair was taken.

Reachable pairs of a window: the 4 actions in every non-terminal cell reachable
from the start in the layout in force during the window (stationary: the 5
inner bridge cells, 20 pairs; changed: plus the 3 path cells, 32 pairs). The steps
taken in those 3 path cells are counted too (does a strategy find the new path at all?).

Criteria: a strategy *keeps visiting* every pair if, in every window after the
first, no reachable pair is left unvisited (in >= 3 of 5 seeds); its visits
*stop* if some reachable pair gets no visit in the last window (in >= 3 of 5
seeds). Expected from Table 1: COIN keeps visiting (infinitely often),
optimistic initialization stops. "No visitation tracking" is checked on the
objects themselves: a strategy tracks visits if its exploration state (the
modules' ``state_dict``, the COIN controller's ``state_dict``) holds a tensor
with one entry per (state, action) pair.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from collections.abc import Sequence

import torch

from coinbench.bridge import Config, Panel, run_group
from coinbench.paths import fresh_out, prepare_out
from coinbench.report import SMOKE_TEST
from torchrl_coin.envs import BridgeEnv
from torchrl_coin.exploration import BoltzmannModule, CountBonus, UCBModule
from torchrl_coin.tabular import QTable, TabularCOIN

WINDOW = 2000
SEEDS_NEEDED = 3


def reachable_cells(env: BridgeEnv, changed: bool) -> list[int]:
    """Non-terminal cells reachable from the start in one layout (breadth-first search)."""
    n, A = env.num_cells, env.num_actions
    off = (n if changed else 0) * A
    nxt = env._dynamics.next_flat
    term = env._dynamics.terminal_flat
    seen, todo = {env.start_state}, [env.start_state]
    while todo:
        s = todo.pop()
        for a in range(A):
            s2 = int(nxt[off + s * A + a])
            if not bool(term[(n if changed else 0) + s2]) and s2 not in seen:
                seen.add(s2)
                todo.append(s2)
    return sorted(seen)


def tracks_visits(state_dict: dict, num_states: int, num_actions: int) -> bool:
    """Whether a state dict holds a per-(state, action) tensor (visitation tracking)."""
    found = []

    def walk(x):
        if isinstance(x, torch.Tensor):
            found.append(tuple(x.shape[-2:]) == (num_states, num_actions))
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, (list, tuple)):
            for v in x:
                walk(v)

    walk(state_dict)
    return any(found)


def build_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """The command's argument parser; ``prog`` names the command in ``--help``."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        default=None,
        help="output folder (default: a fresh runs/bench/table1-<timestamp>; the committed "
        "results: --out benchmarks/results/table1)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"{SMOKE_TEST}: 2,000 episodes, windows of 400; no verdict",
    )
    return parser


def main(argv: Sequence[str] | None = None, *, prog: str | None = None) -> int:
    """Command line; returns 0 (done) or 2 (bad usage: nothing was run)."""
    parser = build_parser(prog)
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as stop:  # --help: 0; bad usage: 2 (argparse printed why)
        return int(stop.code or 0)
    try:
        args.out = str(prepare_out(args.out) if args.out else fresh_out("table1"))
    except OSError as err:
        print(f"{parser.prog}: {err}", file=sys.stderr)
        return 2
    run(args, argv)
    return 0


def run(args: argparse.Namespace, argv: Sequence[str] | None = None) -> dict:
    """Measures Table 1 into ``args.out`` (``args`` from :func:`build_parser`); returns the
    summary, the per-window rows and the run info."""
    torch.set_num_threads(1)
    window = WINDOW
    cfg = Config(episodes=10_000, switch_at_episode=4000)
    if args.quick:
        window = 400
        cfg = Config(episodes=2000, seeds=5, switch_at_episode=800)
    panel = Panel("ns7_det", 7, 0.0, True, window, "table1")
    W = cfg.episodes // window
    K, S = len(cfg.strategies), cfg.seeds
    C = K * S
    env = BridgeEnv(7, nonstationary=False)
    N, A = env.num_cells, env.num_actions
    counts = torch.zeros(C * W * N * A, dtype=torch.long)
    base = torch.arange(C) * W

    def hook(state, action, episode):
        active = episode < cfg.episodes
        w = (episode // window).clamp_max(W - 1)
        idx = (((base + w) * N + state) * A + action)[active]
        counts.index_add_(0, idx, torch.ones_like(idx))

    t0 = time.perf_counter()
    res = run_group([panel], cfg, on_step=hook)
    seconds = time.perf_counter() - t0
    counts = counts.view(K, S, W, N, A)
    switch_window = cfg.switch_at_episode // window
    reach = {False: reachable_cells(env, False), True: reachable_cells(env, True)}
    path = sorted(set(reach[True]) - set(reach[False]))  # the cells the switch opens

    rows = []
    for k, name in enumerate(cfg.strategies):
        for w in range(W):
            cells = reach[w >= switch_window]
            c = counts[k, :, w][:, cells]  # [S, cells, A]
            unvisited = (c == 0).flatten(1).sum(-1)
            rows.append(
                {
                    "strategy": name,
                    "window": f"{w * window + 1}-{(w + 1) * window}",
                    "layout": "changed" if w >= switch_window else "stationary",
                    "reachable_pairs": len(cells) * A,
                    "unvisited_pairs_per_seed": ";".join(str(int(u)) for u in unvisited),
                    "min_visits_per_seed": ";".join(
                        str(int(m)) for m in c.flatten(1).min(-1).values
                    ),
                    "visits_per_seed": ";".join(str(int(v)) for v in c.flatten(1).sum(-1)),
                    "new_path_visits_per_seed": ";".join(
                        str(int(v)) for v in counts[k, :, w][:, path].flatten(1).sum(-1)
                    ),
                }
            )

    # visitation tracking, read off the objects' own state
    table = QTable(N, A, copies=S)
    objects = {
        "eps-greedy": {},  # TorchRL's EGreedyModule keeps eps only; the loop keeps nothing
        "curious": CountBonus(N, A, copies=S).state_dict(),
        "boltzmann": BoltzmannModule(None).state_dict(),
        "ucb1": UCBModule(None, N, A, copies=S).state_dict(),
        "optimistic": {},
        "coin": TabularCOIN(table, every_n_episodes=window).state_dict(),
    }
    summary = []
    for name in cfg.strategies:
        mine = [r for r in rows if r["strategy"] == name]
        unv = torch.tensor(
            [[int(u) for u in r["unvisited_pairs_per_seed"].split(";")] for r in mine]
        )  # [W, S]
        keeps = int(((unv[1:] == 0).all(0)).sum())
        stops = int((unv[-1] > 0).sum())
        summary.append(
            {
                "strategy": name,
                "seeds_visiting_all_pairs_in_every_window_after_first": keeps,
                "seeds_with_unvisited_pairs_in_last_window": stops,
                "keeps_visiting": keeps >= SEEDS_NEEDED,
                "visits_stop": stops >= SEEDS_NEEDED,
                "tracks_visits": tracks_visits(objects[name], N, A),
            }
        )
    coin_row = next(r for r in summary if r["strategy"] == "coin")
    opt_row = next(r for r in summary if r["strategy"] == "optimistic")
    verdict = {
        "coin_keeps_visiting": coin_row["keeps_visiting"],
        "optimistic_visits_stop": opt_row["visits_stop"],
        "coin_keeps_no_visit_counts": not coin_row["tracks_visits"],
    }
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "visits_per_window.csv"), "w", newline="") as f:
        w_ = csv.DictWriter(f, fieldnames=list(rows[0]))
        w_.writeheader()
        w_.writerows(rows)
    with open(os.path.join(args.out, "table1.csv"), "w", newline="") as f:
        w_ = csv.DictWriter(f, fieldnames=list(summary[0]))
        w_.writeheader()
        w_.writerows(summary)
    cmd = "python benchmarks/table1.py " + " ".join(argv if argv is not None else sys.argv[1:])
    info = {
        "command": cmd.strip(),
        "seconds": seconds,
        "env_steps": res["steps"],
        "coin_iterations": res["coin_iterations"],
        "verdict": SMOKE_TEST if args.quick else verdict,
        "machine": f"{platform.platform()}, {os.cpu_count()} CPU cores, no GPU, torch {torch.__version__}",
    }
    with open(os.path.join(args.out, "run_info.json"), "w") as f:
        json.dump(info, f, indent=2)
    coin_later = "; ".join(
        f"{r['window']}: {r['unvisited_pairs_per_seed']} of {r['reachable_pairs']}"
        for r in [r for r in rows if r["strategy"] == "coin"][1:]
    )
    lines = [
        "# Table 1, measured (visits per (s, a) on the non-stationary bridge H=7)",
        "",
        f"Command: `{info['command']}`; {res['steps']:,} env steps in {seconds:.1f} s on "
        f"{info['machine']}.",
        "",
        "Setup and criteria: see the docstring of `benchmarks/table1.py` (windows of "
        f"{window:,} episodes; layout switch after episode {cfg.switch_at_episode:,}).",
        "",
        "| strategy | seeds visiting every reachable pair in every window after the first | "
        "seeds with unvisited pairs in the last window | keeps visiting (∞-often) | "
        "visits stop | tracks visits (per-(s,a) state) |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary:
        lines.append(
            f"| {r['strategy']} | {r['seeds_visiting_all_pairs_in_every_window_after_first']}/"
            f"{S} | {r['seeds_with_unvisited_pairs_in_last_window']}/{S} | "
            f"{'yes' if r['keeps_visiting'] else 'no'} | {'yes' if r['visits_stop'] else 'no'} | "
            f"{'yes' if r['tracks_visits'] else 'no'} |"
        )
    # per strategy and seed: steps taken in the opened cells after the switch
    path_visits = counts[:, :, switch_window:][:, :, :, path].flatten(2).sum(-1)  # [K, S]
    if args.quick:
        lines += ["", f"Verdict: none, {SMOKE_TEST} (--quick: 2,000 episodes).", ""]
    else:
        lines += [
            "",
            f"Verdict: COIN keeps visiting every reachable pair: **{verdict['coin_keeps_visiting']}**; "
            f"optimistic initialization's visits stop: **{verdict['optimistic_visits_stop']}**; "
            f"COIN keeps no visit counts: **{verdict['coin_keeps_no_visit_counts']}**.",
            "",
            "COIN against its criterion (no reachable pair left unvisited in any window after "
            f"the first, in >= {SEEDS_NEEDED} of {S} seeds): "
            f"**{'met' if coin_row['keeps_visiting'] else 'not met'}** "
            f"({coin_row['seeds_visiting_all_pairs_in_every_window_after_first']}/{S} seeds). "
            f"Unvisited reachable pairs per seed, windows after the first: {coin_later}.",
            "",
        ]
    lines += [
        f"Steps taken in the cells the switch opens (cells {path}), after the switch, per "
        "seed: "
        + "; ".join(
            f"{n}: {';'.join(str(int(v)) for v in path_visits[k])}"
            for k, n in enumerate(cfg.strategies)
        )
        + ".",
        "",
        "## Unvisited reachable pairs per window (per seed)",
        "",
        "| strategy | " + " | ".join(r["window"] for r in rows[:W]) + " |",
        "|---|" + "---|" * W,
    ]
    for name in cfg.strategies:
        mine = [r for r in rows if r["strategy"] == name]
        lines.append(
            f"| {name} | "
            + " | ".join(f"{r['unvisited_pairs_per_seed']} of {r['reachable_pairs']}" for r in mine)
            + " |"
        )
    with open(os.path.join(args.out, "table1.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return {"summary": summary, "rows": rows, "info": info}
