"""Two pieces of the suite's update, each timed against an alternative (session 8).

* ``target_pass``: ``FastAllActionDQNLoss.forward`` as it is (two target-network calls,
  on ``s'`` and on ``s``) against the same loss with one call on both batches stacked
  (tried in session 8, not kept), on one batch with CartPole-v1 shapes (the
  suite's 2x256 ReLU MLP, batch 32, weight 0.3);
* ``zero_grad``: ``Optimizer.zero_grad(set_to_none=True)`` against setting each
  parameter's ``grad`` to ``None`` (what the fast loop does now).

Interleaved in one process, median over ``--repeats`` of ``--iters`` calls each, with
float subnormals flushed to zero (as ``train_dqn`` runs), torch threads 1.

Usage::

    python benchmarks/update_pieces.py --repeats 7 --iters 2000 --json out.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings

import torch
from tensordict import TensorDict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import machine, write_result

warnings.filterwarnings("ignore", category=UserWarning)


def _timed(fn, iters: int) -> float:
    """Microseconds per call of ``fn`` (after a short warm-up)."""
    for _ in range(max(1, iters // 10)):
        fn()
    t0 = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - t0) / iters * 1e6


def _losses():
    from torchrl.data import Categorical
    from torchrl.modules import MLP, QValueActor

    from torchrl_coin.training._fast import FastAllActionDQNLoss

    class StackedTargetCall(FastAllActionDQNLoss):
        """The tried form: one target call on ``s'`` and ``s`` stacked."""

        def _target_values(self, target, next_obs, obs):
            both = target(torch.cat([next_obs, obs]))
            n = next_obs.shape[0]
            return both[:n], both[n:]

    spec = Categorical(2)
    actor = QValueActor(
        MLP(in_features=4, out_features=2, num_cells=[256, 256], activation_class=torch.nn.ReLU),
        in_keys=["observation"],
        spec=spec,
    )
    kwargs = dict(action_space=spec, delay_value=True, other_actions_weight=0.3)
    merged = StackedTargetCall(actor, **kwargs)
    separate = FastAllActionDQNLoss(actor, **kwargs)
    for loss in (merged, separate):
        loss.make_value_estimator(gamma=0.99)
    return merged, separate


def _batch(n: int = 32) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "observation": torch.randn(n, 4, generator=g),
            "action": torch.randint(0, 2, (n,), generator=g),
            "next": {
                "observation": torch.randn(n, 4, generator=g),
                "reward": torch.ones(n, 1),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        batch_size=[n],
    )


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--iters", type=int, default=2000)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from torchrl_coin.training import flush_denormals

    merged, separate = _losses()
    batch = _batch()
    out_m, out_s = merged(batch.clone()), separate(batch.clone())
    same = bool(torch.equal(out_m["loss"], out_s["loss"]))
    params = list(merged.parameters())
    optim = torch.optim.Adam(params, lr=1e-3, fused=True)

    def fill_grads():
        for q in params:
            q.grad = torch.zeros_like(q)

    def with_zero_grad():
        fill_grads()
        optim.zero_grad(set_to_none=True)

    def with_none():
        fill_grads()
        for q in params:
            q.grad = None

    pieces = {
        "loss forward, target s' and s in one call (tried)": lambda: merged(batch),
        "loss forward, two target calls (kept)": lambda: separate(batch),
        "grads filled + Optimizer.zero_grad(set_to_none=True) (before)": with_zero_grad,
        "grads filled + p.grad = None per parameter (now)": with_none,
    }
    times: dict[str, list[float]] = {k: [] for k in pieces}
    with flush_denormals(True):
        for rep in range(args.repeats):
            order = list(pieces) if rep % 2 == 0 else list(pieces)[::-1]
            for name in order:
                times[name].append(_timed(pieces[name], args.iters))
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"{v:8.1f} us  {k}")
    out = {
        "median_us": med,
        "runs_us": times,
        "same_loss_value": same,
        "repeats": args.repeats,
        "iters": args.iters,
        "machine": machine(),
        "command": "python " + " ".join(sys.argv),
    }
    write_result(out, args.json)


if __name__ == "__main__":
    main()
