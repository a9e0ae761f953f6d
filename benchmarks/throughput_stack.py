"""Updates/s of one DQN gradient step, the recipe's older fast stack against public means.

One update = the loss's forward and backward, the optimizer's step, clearing the gradients
and the soft target update, on a batch with CartPole-v1's shapes (4 observations, 2
integer actions) already in memory (no sampling, no env). Stacks, side by side in one
process, repeats interleaved (the order reversed every other repeat), median over
``--repeats`` of ``--iters`` updates each, torch threads 1, float subnormals flushed to
zero (as ``train_dqn`` runs):

* ``fast-stack``: the shortcut loss ``FastDQNLoss``, ``Adam(fused=True)``, gradients
  cleared by setting each ``p.grad = None``, and ``PolyakUpdate`` (one
  ``torch._foreach_lerp_`` over the target parameters), where the tree has
  ``torchrl_coin.training._fast_loss`` (commit 07c1c7e and older: run the script from an
  export of such a tree; the recipe now trains with TorchRL's ``DQNLoss``);
* ``plain``: TorchRL's ``DQNLoss``, ``torch.optim.Adam()`` (torch's default
  implementation for CPU tensors), ``zero_grad(set_to_none=True)``, TorchRL's
  ``SoftUpdate``;
* ``plain+foreach``, ``plain+fused``: the same with ``Adam(foreach=True)`` /
  ``Adam(fused=True)``;
* ``plain+fused, FastDQNLoss`` / ``PolyakUpdate`` / ``grad=None``: ``plain+fused`` with
  one piece of the fast stack, what each piece buys on its own;
* ``plain+fused+compile`` (``--compile``): the same update function under
  ``torch.compile`` (TorchRL's sota DQN pattern; compile time is not counted; dynamo's
  recompile limit raised, so that every compiled stack is compiled, none run eagerly);
* ``DQNLoss+fused+PolyakUpdate`` (and ``+compile``): the recipe's stack since the
  shortcut loss is gone (``DQNConfig(fast=True)``, and ``compile=True``);
  ``DQNLoss+fused+PolyakUpdate+grad=None`` (and ``+compile``): the same with the fast
  stack's gradient clearing.

Usage::

    python benchmarks/throughput_stack.py --hidden 64 64 --hidden 256 256 --batch 32 64 \\
        --repeats 5 --iters 400 --compile --json out.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
import warnings

import torch
from tensordict import TensorDict

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import machine, write_result

warnings.filterwarnings("ignore", category=UserWarning)


def _batch(n: int, seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.randn(n, 4, generator=g),
            "action": torch.randint(0, 2, (n,), generator=g),
            "next": {
                "observation": torch.randn(n, 4, generator=g),
                "reward": torch.ones(n, 1),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.rand(n, 1, generator=g) < 0.05,
            },
        },
        batch_size=[n],
    )


def _actor(hidden: tuple[int, ...]):
    from torchrl.data import Categorical
    from torchrl.modules import MLP, QValueActor

    torch.manual_seed(0)
    spec = Categorical(2)
    net = MLP(in_features=4, out_features=2, num_cells=list(hidden), activation_class=torch.nn.ReLU)
    return QValueActor(net, in_keys=["observation"], spec=spec), spec


def _fast_stack_classes():
    """``(FastDQNLoss, PolyakUpdate)`` where this checkout still has them, else ``None``."""
    try:
        from torchrl_coin.training._fast_loss import FastDQNLoss
    except ImportError:
        return None
    return FastDQNLoss, _polyak()


def _polyak():
    from torchrl_coin.training import PolyakUpdate

    return PolyakUpdate


#: stack -> (loss, Adam options, how gradients are cleared, target update, compiled)
STACKS = {
    "fast-stack": ("fast", {"fused": True}, "none", "polyak", False),
    "plain": ("dqn", {}, "zero_grad", "soft", False),
    "plain+foreach": ("dqn", {"foreach": True}, "zero_grad", "soft", False),
    "plain+fused": ("dqn", {"fused": True}, "zero_grad", "soft", False),
    "plain+fused, FastDQNLoss": ("fast", {"fused": True}, "zero_grad", "soft", False),
    "plain+fused, PolyakUpdate": ("dqn", {"fused": True}, "zero_grad", "polyak", False),
    "plain+fused, grad=None": ("dqn", {"fused": True}, "none", "soft", False),
    "plain+fused+compile": ("dqn", {"fused": True}, "zero_grad", "soft", True),
    "DQNLoss+fused+PolyakUpdate": ("dqn", {"fused": True}, "zero_grad", "polyak", False),
    "DQNLoss+fused+PolyakUpdate+compile": ("dqn", {"fused": True}, "zero_grad", "polyak", True),
    "DQNLoss+fused+PolyakUpdate+grad=None": ("dqn", {"fused": True}, "none", "polyak", False),
    "DQNLoss+fused+PolyakUpdate+grad=None+compile": (
        "dqn",
        {"fused": True},
        "none",
        "polyak",
        True,
    ),
}
#: the stacks that use only public TorchRL and torch means
PUBLIC = ("plain", "plain+foreach", "plain+fused", "plain+fused+compile")


def make_update(stack: str, hidden: tuple[int, ...]):
    """``update(batch)`` of one stack (a fresh network with the same seed for each)."""
    from torchrl.objectives import DQNLoss, SoftUpdate

    loss_kind, adam, clear, target, compiled = STACKS[stack]
    actor, spec = _actor(hidden)
    loss_cls = _fast_stack_classes()[0] if loss_kind == "fast" else DQNLoss
    loss = loss_cls(actor, action_space=spec, delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    updater = _polyak()(loss, tau=0.005) if target == "polyak" else SoftUpdate(loss, tau=0.005)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3, **adam)
    params = [p for g in optim.param_groups for p in g["params"]]

    def update(batch):
        out = loss(batch)
        if clear == "none":
            for p in params:
                p.grad = None
        else:
            optim.zero_grad(set_to_none=True)
        out["loss"].backward()
        optim.step()
        updater.step()
        return out["loss"].detach()

    return torch.compile(update) if compiled else update


def _timed(update, batches: list, iters: int) -> float:
    """Updates per second over ``iters`` updates (after ``iters // 10`` warm-up ones)."""
    for i in range(max(1, iters // 10)):
        update(batches[i % len(batches)])
    t0 = time.perf_counter()
    for i in range(iters):
        update(batches[i % len(batches)])
    return iters / (time.perf_counter() - t0)


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            cwd=os.path.dirname(os.path.abspath(__file__)),
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument(
        "--hidden", type=int, nargs="+", action="append", help="hidden sizes (repeatable)"
    )
    p.add_argument("--batch", type=int, nargs="+", default=[32, 64], help="batch sizes")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats")
    p.add_argument("--iters", type=int, default=1000, help="updates per repeat")
    p.add_argument("--compile", action="store_true", help="add plain+fused+compile")
    p.add_argument("--json", default=None, help="write the result here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    # every compiled stack compiles the same update function for other objects; past
    # dynamo's recompile limit (8) it would silently run eagerly
    torch._dynamo.config.recompile_limit = 64
    from torchrl_coin.training import flush_denormals

    hiddens = [tuple(h) for h in (args.hidden or [[256, 256]])]
    have_fast = _fast_stack_classes() is not None
    stacks = [
        s
        for s, parts in STACKS.items()
        if (have_fast or parts[0] != "fast") and (args.compile or not parts[4])
    ]
    rows = []
    with flush_denormals(True):
        for hidden in hiddens:
            for n in args.batch:
                batches = [_batch(n, seed) for seed in range(16)]
                updates = {}
                for s in stacks:
                    updates[s] = make_update(s, hidden)
                    t0 = time.perf_counter()
                    updates[s](batches[0])  # builds (and, compiled, compiles) it
                    if s.endswith("compile"):
                        print(f"  compile {hidden} b{n}: {time.perf_counter() - t0:.1f} s")
                runs: dict[str, list[float]] = {s: [] for s in stacks}
                for rep in range(args.repeats):
                    for s in stacks if rep % 2 == 0 else stacks[::-1]:
                        runs[s].append(_timed(updates[s], batches, args.iters))
                med = {s: statistics.median(v) for s, v in runs.items()}
                best_public = max(v for s, v in med.items() if s in PUBLIC)
                for s in stacks:
                    rows.append(
                        {
                            "hidden": list(hidden),
                            "batch": n,
                            "stack": s,
                            "updates_per_s": med[s],
                            "runs": runs[s],
                            "vs_best_public": med[s] / best_public,
                        }
                    )
                    print(
                        f"{'x'.join(map(str, hidden)):>8} b{n:<3} {s:<44} "
                        f"{med[s]:8.0f} updates/s  ({med[s] / best_public:.2f}x best public)"
                    )
    write_result(
        {
            "rows": rows,
            "repeats": args.repeats,
            "iters": args.iters,
            "commit": _commit(),
            "machine": machine(),
            "command": "python " + " ".join(sys.argv),
        },
        args.json,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
