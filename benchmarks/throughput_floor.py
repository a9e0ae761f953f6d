"""What one DQN step costs at the bottom: the floor under the suite's loop.

The target for the suite's loop (TorchRL ``Collector``, replay buffer, ``DQNLoss``) is to run
at 1.3x stable-baselines3's steps/s. This script measures the pieces that no change to
*our* code removes, each interleaved with its alternative in one process (median of
``--repeats``):

* ``env``: one ``step_and_maybe_reset`` of the TorchRL env the loop uses (``GymWrapper``
  + ``RewardSum``, as ``train_dqn`` builds it), the same through a minimal ``EnvBase``
  of our own (gym step, one ``TensorDict`` out, the episode return kept in Python),
  and the bare gymnasium ``step``;
* ``grad``: forward + backward of the DQN loss on a 2x256 MLP, batch 32 (online pass on
  ``s``, target pass on ``s'``, Huber-free MSE), eager and under ``torch.compile``
  (the compile time is reported separately);
* ``adam``: ``Adam.step`` on the MLP's parameters: fused, foreach, per-parameter, and
  fused on one flat parameter;

Everything runs with float subnormals flushed to zero, as ``train_dqn`` runs (without
it the Adam rows grow with the repeats: the moments of parameters whose gradient is
zero decay into the subnormal range; ``benchmarks/adam_denormals.py`` measures that);
* ``update``: the bare update (loss forward, backward, fused Adam, a ``_foreach_lerp_``
  polyak step), i.e. the steps/s a loop with free collection and sampling would reach.

Usage::

    python benchmarks/throughput_floor.py --repeats 5 --json out.json
    python benchmarks/throughput_floor.py --no-compile   # skip the ~30 s compile
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time
import warnings

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from throughput import machine, write_result

warnings.filterwarnings("ignore", category=UserWarning)


def _mlp(n_in: int, n_out: int) -> torch.nn.Sequential:
    return torch.nn.Sequential(
        torch.nn.Linear(n_in, 256),
        torch.nn.ReLU(),
        torch.nn.Linear(256, 256),
        torch.nn.ReLU(),
        torch.nn.Linear(256, n_out),
    )


def _timed(fn, iters: int) -> float:
    """Microseconds per call of ``fn`` (after a short warm-up)."""
    for _ in range(max(1, iters // 10)):
        fn()
    t0 = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - t0) / iters * 1e6


def minimal_gym_env(env_id: str):
    """The least a TorchRL ``EnvBase`` can do for a discrete-action gymnasium env.

    Gym step, one ``TensorDict`` out, the episode return kept in Python and written at
    ``episode_reward`` (what ``RewardSum`` writes), no transforms. A benchmark-only
    comparison point for TorchRL's ``GymWrapper`` + ``TransformedEnv``; the suite does
    not use it.
    """
    import gymnasium as gym
    from tensordict import TensorDict
    from torchrl.data import Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase

    class MinimalGymEnv(EnvBase):
        """The least an EnvBase can do for a discrete-action gymnasium env."""

        def __init__(self, env_id: str) -> None:
            super().__init__()
            self.gym_env = gym.make(env_id)
            shape = self.gym_env.observation_space.shape
            self.observation_spec = Composite(
                observation=Unbounded(shape, dtype=torch.float32),
                episode_reward=Unbounded((1,), dtype=torch.float32),
            )
            self.action_spec = Categorical(int(self.gym_env.action_space.n))
            self.reward_spec = Unbounded((1,), dtype=torch.float32)
            self._return = 0.0

        def _reset(self, td):
            obs, _ = self.gym_env.reset()
            self._return = 0.0
            no = torch.zeros(1, dtype=torch.bool)
            return TensorDict(
                observation=torch.as_tensor(obs, dtype=torch.float32),
                episode_reward=torch.zeros(1),
                done=no,
                terminated=no.clone(),
                truncated=no.clone(),
            )

        def _step(self, td):
            obs, r, term, trunc, _ = self.gym_env.step(int(td.get("action")))
            self._return += r
            return TensorDict(
                observation=torch.as_tensor(obs, dtype=torch.float32),
                reward=torch.tensor([r], dtype=torch.float32),
                episode_reward=torch.tensor([self._return], dtype=torch.float32),
                done=torch.tensor([term or trunc]),
                terminated=torch.tensor([term]),
                truncated=torch.tensor([trunc]),
            )

        def _set_seed(self, seed):
            self.gym_env.reset(seed=seed)

    return MinimalGymEnv(env_id)


def env_pieces(env_id: str) -> dict:
    """Callables for one env step: TorchRL's env, a minimal EnvBase, bare gymnasium."""
    import gymnasium as gym

    from torchrl_coin.training import make_env

    def stepper(env):
        state = {"td": env.reset(), "i": 0}

        def step():
            td = state["td"]
            state["i"] += 1
            td.set("action", torch.tensor(state["i"] % 2))
            _, state["td"] = env.step_and_maybe_reset(td)

        return step

    torchrl_env = make_env(env_id, 0, categorical_action_encoding=True, step_counter=False)
    minimal = minimal_gym_env(env_id)
    minimal.set_seed(0)
    bare = gym.make(env_id)
    bare.reset(seed=0)
    count = {"i": 0}

    def bare_step():
        count["i"] += 1
        _, _, term, trunc, _ = bare.step(count["i"] % 2)
        if term or trunc:
            bare.reset()

    return {
        "torchrl_env_step": stepper(torchrl_env),
        "minimal_envbase_step": stepper(minimal),
        "gymnasium_step": bare_step,
    }


def update_pieces(compile_loss: bool) -> tuple[dict, float | None]:
    """Callables for the update's pieces on a 2x256 MLP, batch 32 (CartPole's shapes)."""
    torch.manual_seed(0)
    net = _mlp(4, 2)
    target = copy.deepcopy(net).requires_grad_(False)
    b = 32
    obs, next_obs = torch.randn(b, 4), torch.randn(b, 4)
    action = torch.randint(0, 2, (b, 1))
    reward, not_done = torch.randn(b), torch.ones(b)

    def loss_fn(obs, action, reward, next_obs, not_done):
        q = net(obs).gather(-1, action).squeeze(-1)
        with torch.no_grad():
            y = reward + 0.99 * not_done * target(next_obs).max(-1).values
        return (q - y).pow(2).mean()

    def grad(fn):
        def run():
            net.zero_grad(set_to_none=True)
            fn(obs, action, reward, next_obs, not_done).backward()

        return run

    pieces = {"grad_eager": grad(loss_fn)}
    compile_s = None
    if compile_loss:
        compiled = torch.compile(loss_fn)
        t0 = time.perf_counter()
        grad(compiled)()
        compile_s = time.perf_counter() - t0
        pieces["grad_compiled"] = grad(compiled)

    params = list(net.parameters())
    flat = torch.nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
    flat.grad = torch.randn_like(flat)
    adams = {
        "adam_fused": torch.optim.Adam(params, lr=1e-3, fused=True),
        "adam_foreach": torch.optim.Adam(params, lr=1e-3, foreach=True),
        "adam_per_parameter": torch.optim.Adam(params, lr=1e-3, foreach=False),
        "adam_fused_flat": torch.optim.Adam([flat], lr=1e-3, fused=True),
    }
    grad(loss_fn)()  # every parameter has a gradient
    for name, opt in adams.items():
        pieces[name] = opt.step

    update_opt = torch.optim.Adam(net.parameters(), lr=1e-3, fused=True)
    tparams = list(target.parameters())

    def full_update():
        net.zero_grad(set_to_none=True)
        loss_fn(obs, action, reward, next_obs, not_done).backward()
        update_opt.step()
        torch._foreach_lerp_(tparams, params, 0.005)

    pieces["bare_update"] = full_update
    return pieces, compile_s


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env", default="CartPole-v1")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--iters", type=int, default=1000, help="calls per piece per repeat")
    p.add_argument("--no-compile", action="store_true", help="skip torch.compile")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    from torchrl_coin.training import flush_denormals

    with flush_denormals():
        out = _measure(args)
    write_result(out, args.json)


def _measure(args) -> dict:
    pieces = env_pieces(args.env)
    more, compile_s = update_pieces(not args.no_compile)
    pieces.update(more)
    times: dict[str, list[float]] = {k: [] for k in pieces}
    for rep in range(args.repeats):
        names = list(pieces) if rep % 2 == 0 else list(pieces)[::-1]
        for name in names:
            times[name].append(_timed(pieces[name], args.iters))
        print(f"repeat {rep} done", flush=True)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        print(f"{k:22s} {v:9.1f} us")
    ceiling = 1e6 / (med["bare_update"] + med["gymnasium_step"])
    print(f"bare update + bare gym step: {ceiling:.0f} steps/s (the ceiling)")
    if compile_s is not None:
        print(f"torch.compile of the loss: {compile_s:.1f} s")
    out = {
        "env": args.env,
        "repeats": args.repeats,
        "iters": args.iters,
        "median_us": med,
        "runs_us": times,
        "ceiling_steps_per_s": ceiling,
        "compile_s": compile_s,
        "flush_denormal": True,
        "machine": machine(),
        "command": "python " + " ".join(sys.argv),
    }
    return out


if __name__ == "__main__":
    main()
