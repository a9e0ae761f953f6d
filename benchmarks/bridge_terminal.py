"""Terminal modes of the dual-COIN offset on the tabular bridge: plain, closed form, absorbing.

The bridge has both kinds of terminal state: falls (-10, failure) and goals (+10, +30,
and +40 after the non-stationary switch). Tabular Q-learning with greedy actions learns on
the shifted reward ``r' = r - B + terminated * gamma * V_T`` (the formula of
``torchrl_coin.RewardOffset.shift``), with the terminal value ``V_T``:

* ``plain``: 0 (the paper's ``r - B``);
* ``closed-form``: ``-B / (1 - gamma)`` at once;
* ``absorbing``: a learned absorbing value, updated with every Q-update at the Q-learning
  rate on its self-loop target, ``V <- V + alpha * (-B + gamma * V - V)``, so it lags a
  raised offset the way every Q-value does (``RewardOffset.update_absorbing`` with
  ``absorbing_tau = alpha``);
* ``capped-ending`` (only with ``--modes``): ``RewardOffset(terminal="capped",
  ending_floor=True)``. No step of the bridge pays a positive reward, so its cap is 0 and
  ``V_T = -min(B / (1 - gamma), m)``, ``m`` the largest terminal reward the copy has seen
  (at least 0).

Dual-COIN raises ``B`` on Figure 2's fixed schedule (every 2,000 episodes deterministic,
4,000 stochastic) by the paper's ``b_dual = (1 - gamma) / (1 - gamma^T) * max_s (max_a Q -
min_a Q) + eps_b`` over visited states, starting from ``B = eps_b``. Each copy (seed) is
its own agent; the table is zero-initialised. Everything else is the bridge benchmark's
setting (alpha 0.1, gamma 0.99, time limit 4H, 10,000 episodes, 5 seeds).

With ``--bonus start`` every iteration adds ``0.5 * B0`` instead (``B0 = eps_b``: no step
of the bridge pays a positive reward, so a start on the median per-step reward stays at
``eps_b``), the bonus of ``DualCOIN(bonus_rule="start", start_basis="median")``: the
terminal modes under a small offset, where ``b_dual`` makes it large. ``--start`` sets the
initial offset (default ``eps_b``; 0.5 is ``DualCOIN(start_floor=0.5)`` on the bridge) and
with ``--bonus start`` each iteration then adds half of it.

Usage (seconds on a CPU core)::

    python benchmarks/bridge_terminal.py --out benchmarks/results/bridge_terminal
    python benchmarks/bridge_terminal.py --bonus start \
        --out benchmarks/results/bridge_terminal/start_bonus
    python benchmarks/bridge_terminal.py --bonus start --start 0.5 \
        --modes plain closed-form capped-ending \
        --out benchmarks/results/bridge_terminal/ending_floor
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import torch

from torchrl_coin.envs import BridgeEnv

#: the modes run by default (their copies' layout fixes the committed results' random
#: streams), and every mode ``--modes`` can pick
MODES = ("plain", "closed-form", "absorbing")
ALL_MODES = (*MODES, "capped-ending")
#: name, H, slip probability, non-stationary, COIN period (episodes), optimum before/after
PANELS = (
    ("h15_det", 15, 0.0, False, 2000, 30.0),
    ("h15_stoch", 15, 0.01, False, 4000, 30.0),
    ("ns7_det", 7, 0.0, True, 2000, 40.0),
)
ALPHA, GAMMA, EPS_B, EPISODES, SEEDS, SWITCH = 0.1, 0.99, 0.1, 10_000, 5, 5000


#: the bonus of an iteration: the paper's ``b_dual``, or half the start offset ``eps_b``
BONUSES = ("paper", "start")


def run(
    H: int,
    slip: float,
    ns: bool,
    every: int,
    seed: int = 0,
    bonus: str = "paper",
    start: float = EPS_B,
    modes: tuple[str, ...] = MODES,
) -> dict[str, torch.Tensor]:
    """Returns ``{mode: [SEEDS, EPISODES]}`` undiscounted episode returns; the modes run
    as copies of one batched env (copy ``m * SEEDS + j``: mode ``m``, seed ``j``)."""
    if bonus not in BONUSES:
        raise ValueError(f"bridge_terminal: bonus must be one of {BONUSES}, got {bonus!r}.")
    unknown = [m for m in modes if m not in ALL_MODES]
    if unknown or not modes:
        raise ValueError(f"bridge_terminal: modes must be among {ALL_MODES}, got {modes!r}.")
    torch.manual_seed(seed)
    C = len(modes) * SEEDS
    env = BridgeEnv(
        H,
        slip_prob=slip,
        batch_size=C,
        seed=seed * 1000 + H,
        switch_at_episode=SWITCH if ns else None,
    )
    N, A = env.num_cells, env.num_actions
    mode = torch.tensor([ALL_MODES.index(m) for m in modes]).repeat_interleave(SEEDS)
    plain, closed = mode == ALL_MODES.index("plain"), mode == ALL_MODES.index("closed-form")
    absorbing = mode == ALL_MODES.index("absorbing")
    ending = mode == ALL_MODES.index("capped-ending")
    cap = 4 * H
    horizon_factor = (1 - GAMMA) / (1 - GAMMA**cap)
    q = torch.zeros(C, N, A)
    visited = torch.zeros(C, N, dtype=torch.bool)
    offset = torch.full((C,), float(start))
    v_abs = torch.zeros(C)
    ending_max = torch.zeros(C)  # capped-ending's m: the largest terminal reward, at least 0
    zeros = torch.zeros(C)
    returns = torch.zeros(C, EPISODES)
    ep = torch.zeros(C, dtype=torch.long)
    ep_ret = torch.zeros(C)
    steps = torch.zeros(C, dtype=torch.long)
    idx = torch.arange(C)
    state = env.reset_tensors()
    torch.set_grad_enabled(False)
    while int(ep.min()) < EPISODES:
        visited[idx, state] = True
        action = q[idx, state].argmax(-1)
        nxt, reward, term = env.step_tensors(action, validate=False)
        ending_max = torch.where(term, torch.maximum(ending_max, reward), ending_max)
        capped_ending = -torch.minimum(offset / (1 - GAMMA), ending_max)
        v_term = torch.where(plain, zeros, torch.where(closed, -offset / (1 - GAMMA), v_abs))
        v_term = torch.where(ending, capped_ending, v_term)
        shifted = reward - offset + term.float() * GAMMA * v_term
        boot = torch.where(term, zeros, GAMMA * q[idx, nxt].max(-1).values)
        q[idx, state, action] += ALPHA * (shifted + boot - q[idx, state, action])
        v_abs = torch.where(absorbing, v_abs + ALPHA * (-offset + GAMMA * v_abs - v_abs), v_abs)
        ep_ret += reward
        steps += 1
        done = term | (steps >= cap)
        live = done & (ep < EPISODES)
        returns[idx[live], ep[live]] = ep_ret[live]
        ep += done.long()
        # the fixed schedule: a COIN iteration for each copy that just completed a period
        fire = done & (ep % every == 0) & (ep < EPISODES)
        if bool(fire.any()):
            qv = q[fire]
            gap = (qv.max(-1).values - qv.min(-1).values).masked_fill(~visited[fire], 0.0)
            if bonus == "paper":
                offset[fire] += horizon_factor * gap.max(-1).values + EPS_B
            else:
                offset[fire] += 0.5 * float(start)
        ep_ret = ep_ret.masked_fill(done, 0.0)
        steps = steps.masked_fill(done, 0)
        state = env.reset_tensors(done)
    torch.set_grad_enabled(True)
    return {m: returns[i * SEEDS : (i + 1) * SEEDS] for i, m in enumerate(modes)}


def summarise(returns: torch.Tensor, optimum: float, ns: bool) -> dict:
    last = returns[:, -100:].mean(-1)
    reached = last >= optimum - 0.5
    hit = returns >= optimum - 0.5
    start = SWITCH if ns else 0
    first = [(int(h[start:].nonzero()[0]) + start if bool(h[start:].any()) else None) for h in hit]
    out = {
        "final_mean": round(float(last.mean()), 2),
        "seeds_at_optimum": int(reached.sum()),
        "first_optimal_episode": first,
    }
    if ns:
        before = returns[:, SWITCH - 100 : SWITCH].mean(-1)
        out["seeds_at_30_before_switch"] = int((before >= 29.5).sum())
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="bridge_terminal", description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None, help="folder for results.json and summary.md")
    p.add_argument("--bonus", default="paper", choices=BONUSES, help="an iteration's bonus")
    p.add_argument("--start", type=float, default=EPS_B, help="the initial offset B0")
    p.add_argument(
        "--modes", nargs="+", default=list(MODES), choices=ALL_MODES, help="terminal modes to run"
    )
    args = p.parse_args(argv)
    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()  # the code that runs: read before the runs
    t0 = time.perf_counter()
    rows = []
    for name, H, slip, ns, every, optimum in PANELS:
        by_mode = run(
            H, slip, ns, every, bonus=args.bonus, start=args.start, modes=tuple(args.modes)
        )
        for mode in args.modes:
            res = summarise(by_mode[mode], optimum, ns)
            rows.append({"panel": name, "mode": mode, **res})
            print(name, mode, res, flush=True)
    info = {
        "command": "python benchmarks/bridge_terminal.py " + " ".join(sys.argv[1:]),
        "code_commit": commit,
        "seconds": round(time.perf_counter() - t0, 1),
        "settings": {
            "alpha": ALPHA,
            "gamma": GAMMA,
            "eps_b": EPS_B,
            "bonus": args.bonus,
            "start": args.start,
            "modes": list(args.modes),
            "episodes": EPISODES,
            "seeds": SEEDS,
            "switch_at_episode": SWITCH,
        },
    }
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps({"info": info, "rows": rows}, indent=1))
        lines = [
            "| panel | terminal | seeds at the optimum (last 100 episodes) | mean of the last 100 | first optimal episode per seed |",
            "|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {r['panel']} | {r['mode']} | {r['seeds_at_optimum']} of {SEEDS} | "
                f"{r['final_mean']} | {r['first_optimal_episode']} |"
            )
        (out / "summary.md").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
