"""Dual-COIN DQN with TorchRL, in one file.

Trains a DQN agent on a Gymnasium env (CartPole-v1 by default) with dual-COIN
exploration (a reward offset raised at COIN iterations, with annealed epsilon-greedy
acting by default, greedy with ``--acting greedy``) or with annealed epsilon-greedy
alone, and writes a CSV of episode returns and a PNG learning curve into ``--out``.

    python examples/dqn_coin.py --total-steps 50000 --out results   # the default: about 3 minutes

(on two CPU cores: one gradient step per env step).

Everything is plain TorchRL: ``GymEnv`` + ``StepCounter`` + ``RewardSum``, an MLP
``QValueActor``, a ``Collector``, ``ReplayBuffer(LazyTensorStorage,
transform=RewardOffset)``, ``DQNLoss`` (or, with ``--loss all-action``,
``AllActionDQNLoss`` with weight 0.3 on the untaken actions) + ``SoftUpdate``, an
``EGreedyModule``. COIN adds two objects: the ``RewardOffset`` in the replay buffer and
the ``DualCOIN`` controller, both at the package's defaults unless a flag says otherwise.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import itertools
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate
from tqdm import tqdm

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import make_bonus_rule, make_trigger
from torchrl_coin.objectives import AllActionDQNLoss


@dataclass
class Args:
    env_id: str = "CartPole-v1"
    """Gymnasium environment id."""
    total_steps: int = 50_000
    """Environment steps to train for."""
    seed: int = 0
    """Random seed (torch, env, COIN's state sampler)."""
    strategy: str = "dual-coin"
    """'dual-coin' (COIN's offset and controller) or 'egreedy' (annealed epsilon-greedy, no offset)."""
    acting: str = "egreedy"
    """dual-coin's acting: 'egreedy' (annealed epsilon-greedy, the package default) or 'greedy' (the paper's)."""
    out: str = "results"
    """Output folder for the CSV and the PNG."""
    gamma: float = 0.99
    """Discount factor."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 32
    """Minibatch size (one gradient step per env step)."""
    learning_starts: int = 1000
    """Env steps before the first gradient step."""
    terminal: str = "capped"
    """Terminal value of the offset: 'capped' (the package default), 'closed-form', 'absorbing' or 'plain' (the paper's r - B)."""
    cap: str = "median"
    """'capped': the per-step reward c of its terminal value, 'median' (the package default) or 'largest'."""
    ending_floor: bool = True
    """'capped': charge an ending at least the largest terminal reward found (the package default)."""
    dispersion_threshold: float = 0.05
    """Dispersion triggers: COIN fires when std/|mean| of the last 10 returns is under this."""
    bonus_rule: str = "start"
    """'start' (the package default: half the start offset), 'scaled', 'reference' (the authors' code) or 'paper' (b_dual)."""
    trigger: str = "converged"
    """'converged' (the package default), 'one-shot' or 'dispersion' (on stable returns)."""
    loss: str = "dqn"
    """'dqn' (DQNLoss, the package default), 'all-action' (AllActionDQNLoss) or 'auto': all-action with COIN, dqn otherwise."""
    other_actions_weight: float = 0.3
    """All-action loss: weight of the untaken actions' term (the package default; 1 is the authors' loss)."""


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each dataclass field: the ``--help`` text."""
    body = ast.parse(inspect.getsource(cls)).body[0].body
    docs = {}
    for node, nxt in itertools.pairwise(body):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr):
            docs[node.target.id] = str(nxt.value.value)
    return docs


def parse_args(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    docs = field_docs(Args)
    for f in dataclasses.fields(Args):
        flag = "--" + f.name.replace("_", "-")
        doc = f"{docs.get(f.name, '')} (default: {f.default})"
        if f.type == "bool":
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=f.default, help=doc
            )
        else:
            kind = {"int": int, "float": float, "str": str}[f.type]
            parser.add_argument(flag, type=kind, default=f.default, help=doc)
    args = Args(**vars(parser.parse_args(argv)))
    if args.strategy not in ("dual-coin", "egreedy"):
        parser.error(f"--strategy must be 'dual-coin' or 'egreedy', got {args.strategy!r}")
    if args.acting not in ("egreedy", "greedy"):
        parser.error(f"--acting must be 'egreedy' or 'greedy', got {args.acting!r}")
    if args.loss not in ("auto", "all-action", "dqn"):
        parser.error(f"--loss must be 'auto', 'all-action' or 'dqn', got {args.loss!r}")
    return args


def make_env(env_id: str, seed: int) -> TransformedEnv:
    env = TransformedEnv(GymEnv(env_id), Compose(StepCounter(), RewardSum()))
    env.set_seed(seed)
    return env


def run(args: Args, progress: bool = True) -> dict:
    """Trains one agent; returns episode returns, COIN's state and the wall time."""
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    env = make_env(args.env_id, args.seed)
    horizon = env.base_env._env.spec.max_episode_steps

    # Q-network: an MLP QValueActor (greedy argmax over its action values)
    num_actions = env.action_spec.space.n
    qnet = QValueActor(
        MLP(out_features=num_actions, num_cells=[256, 256]),
        in_keys=["observation"],
        spec=env.action_spec,
    )
    qnet(env.reset())

    # COIN: the offset lives in the replay buffer (raw rewards stored, r - B at sample time)
    coin = offset = None
    if args.strategy == "dual-coin":
        capped = {"cap": args.cap, "ending_floor": args.ending_floor}
        offset = RewardOffset(
            terminal=args.terminal,
            gamma=args.gamma,
            **(capped if args.terminal == "capped" else {}),
        )
    greedy = None  # the epsilon-greedy module, if the agent dithers
    if args.strategy == "egreedy" or args.acting == "egreedy":
        greedy = EGreedyModule(
            env.action_spec, eps_init=1.0, eps_end=0.05, annealing_num_steps=args.total_steps // 5
        )
    policy = qnet if greedy is None else TensorDictSequential(qnet, greedy)

    buffer = ReplayBuffer(
        storage=LazyTensorStorage(100_000), batch_size=args.batch_size, transform=offset
    )
    all_action = args.loss == "all-action" or (args.loss == "auto" and offset is not None)
    loss_cls = AllActionDQNLoss if all_action else DQNLoss
    extra = {"other_actions_weight": args.other_actions_weight} if all_action else {}
    loss = loss_cls(qnet, action_space=env.action_spec, delay_value=True, **extra)
    loss.make_value_estimator(gamma=args.gamma)
    if offset is not None:
        trigger = args.trigger
        if trigger in ("one-shot", "dispersion"):  # the dispersion triggers' threshold
            trigger = make_trigger(trigger, threshold=args.dispersion_threshold)
        rule = args.bonus_rule
        if rule == "paper":  # b_dual needs the horizon T
            rule = make_bonus_rule("paper", gamma=args.gamma, horizon=horizon)
        coin = DualCOIN(
            offset,
            qnet,
            buffer,
            gamma=args.gamma,
            bonus_rule=rule,
            trigger=trigger,
            loss_module=loss,
            seed=args.seed,
        )
    target_update = SoftUpdate(loss, tau=0.005)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)

    collector = Collector(
        env,
        policy,
        frames_per_batch=1,
        total_frames=args.total_steps,
        auto_register_policy_transforms=False,
    )
    rows = []  # (env step, episode return, offset)
    frames = 0
    start = time.perf_counter()
    bar = tqdm(total=args.total_steps, disable=not progress, desc=args.strategy)
    for batch in collector:
        if coin is not None:
            coin.observe(batch)  # finished-episode returns feed the trigger
        buffer.extend(batch)
        frames += batch.numel()
        if batch["next", "done"].any():
            for ret in batch["next", "episode_reward"][batch["next", "done"]].tolist():
                rows.append((frames, ret, coin.offset if coin else 0.0))
        if frames >= args.learning_starts:
            sample = buffer.sample()
            loss_value = loss(sample)["loss"]
            optim.zero_grad()
            loss_value.backward()
            optim.step()
            target_update.step()
            if coin is not None:
                coin.observe_loss(sample)  # learner updates and TD errors
        if coin is not None:
            coin.step()  # a COIN iteration when the trigger fires
        if greedy is not None:
            greedy.step(batch.numel())
        bar.update(batch.numel())
        if rows:
            bar.set_postfix(ret=f"{rows[-1][1]:.0f}", B=f"{rows[-1][2]:.2f}", refresh=False)
    bar.close()
    collector.shutdown()
    return {
        "rows": rows,
        "iterations": coin.iterations if coin else 0,
        "offset": coin.offset if coin else 0.0,
        "wall_time": time.perf_counter() - start,
    }


def save(args: Args, result: dict) -> Path:
    from torchrl_coin.results import smooth, write_episode_csv

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = f"{args.env_id}__{args.strategy}__{args.seed}"
    steps = [r[0] for r in result["rows"]]
    rets = [r[1] for r in result["rows"]]
    offsets = [r[2] for r in result["rows"]]
    csv_path = write_episode_csv(out / f"{name}.csv", steps, rets, extra={"offset": offsets})
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the plot is optional; the CSV is the result
        print("matplotlib is not installed: skipped the PNG (pip install matplotlib)")
        return csv_path
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(steps, rets, alpha=0.3, label="episode return")
    ax.plot(steps, smooth(rets, 10), label="mean of last 10")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return")
    ax.set_title(f"{args.env_id}: {args.strategy} (seed {args.seed})")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=100)
    plt.close(fig)
    return csv_path


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    result = run(args)
    path = save(args, result)
    last = [r[1] for r in result["rows"][-10:]]
    print(
        f"{args.env_id} {args.strategy} seed {args.seed}: {len(result['rows'])} episodes, "
        f"last-10 mean return {sum(last) / max(len(last), 1):.1f}, "
        f"COIN iterations {result['iterations']}, offset {result['offset']:.3f}, "
        f"{args.total_steps / result['wall_time']:.0f} steps/s -> {path}"
    )


if __name__ == "__main__":
    main()
