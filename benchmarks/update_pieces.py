"""Two pieces of the suite's update, each timed against an alternative.

(Its committed output, ``benchmarks/results/throughput/update_pieces_cartpole.*``, also
timed a third piece, the target passes of the all-action shortcut loss the recipe had at
that commit; the recipe now runs TorchRL's own ``DQNLoss`` forward, see
``benchmarks/throughput_stack.py``.)

* ``zero_grad``: ``Optimizer.zero_grad(set_to_none=True)`` against setting each
  parameter's ``grad`` to ``None`` (what the fast loop did until it measured under 10% of
  a whole update at the recipe's 2x256, ``benchmarks/results/throughput/stack_cartpole.txt``;
  the loop clears them with ``zero_grad`` again);
* ``adam``: ``Adam(fused=True).step()`` against calling the fused kernel it ends in
  (``torch._fused_adam_`` on the optimizer's own state lists, after the step-count
  increment ``Adam`` does), i.e. what the optimizer's Python wrappers cost. The two
  give bit-identical parameters (checked here); the loop keeps ``Adam.step``: the
  kernel is a private torch op.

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
import warnings

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import machine, write_result
from throughput_floor import _mlp, _timed

warnings.filterwarnings("ignore", category=UserWarning)


class _AdamSide:
    """A 2x256 MLP with gradients and a fused ``Adam``, stepped one of two ways."""

    def __init__(self, direct: bool) -> None:
        torch.manual_seed(0)
        self.net = _mlp(4, 2)
        self.params = list(self.net.parameters())
        self.optim = torch.optim.Adam(self.params, lr=1e-3, fused=True)
        self.direct = direct
        self.fill(0)
        self.optim.step()  # creates the state
        self.read_state()

    def read_state(self) -> None:
        """The optimizer's state tensors, as lists for the kernel."""
        state = [self.optim.state[p] for p in self.params]
        self.exp_avg = [s["exp_avg"] for s in state]
        self.exp_avg_sq = [s["exp_avg_sq"] for s in state]
        self.steps = [s["step"] for s in state]

    def fill(self, seed: int) -> None:
        g = torch.Generator().manual_seed(seed)
        for p in self.params:
            p.grad = torch.randn(p.shape, generator=g)

    def step(self) -> None:
        if not self.direct:
            self.optim.step()
            return
        group = self.optim.param_groups[0]
        torch._foreach_add_(self.steps, 1)
        torch._fused_adam_(
            self.params,
            [p.grad for p in self.params],
            self.exp_avg,
            self.exp_avg_sq,
            [],
            self.steps,
            amsgrad=False,
            lr=group["lr"],
            beta1=group["betas"][0],
            beta2=group["betas"][1],
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )

    def same_after(self, other: _AdamSide, n: int) -> bool:
        """``n`` steps of both sides on the same gradients: the same parameters?

        Call on a fresh pair (both start from the same seed and the same first step).
        """
        for i in range(n):
            self.fill(i + 1)
            other.fill(i + 1)
            self.step()
            other.step()
        return all(torch.equal(a, b) for a, b in zip(self.params, other.params))


def _adam_pair() -> tuple[_AdamSide, _AdamSide]:
    return _AdamSide(direct=False), _AdamSide(direct=True)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--iters", type=int, default=2000)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from torchrl_coin.training import flush_denormals

    params = list(_mlp(4, 2).parameters())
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

    check_a, check_b = _adam_pair()
    same_adam = check_a.same_after(check_b, 50)
    adam_a, adam_b = _adam_pair()

    pieces = {
        "grads filled + Optimizer.zero_grad(set_to_none=True) (the loop)": with_zero_grad,
        "grads filled + p.grad = None per parameter (tried)": with_none,
        "Adam(fused=True).step() (kept)": adam_a.step,
        "torch._fused_adam_ on Adam's state (tried)": adam_b.step,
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
        "same_parameters_after_50_adam_steps": same_adam,
        "repeats": args.repeats,
        "iters": args.iters,
        "machine": machine(),
        "command": "python " + " ".join(sys.argv),
    }
    write_result(out, args.json)


if __name__ == "__main__":
    main()
