"""A checkpoint of the recommended configuration restores a run that continues bit for bit.

The loop is the quick start's on the bridge (a cheap env): collect 10 frames, observe,
extend, one gradient step per frame, step. The checkpoint holds the network and its
target (the loss), the optimiser, the replay buffer (with its RewardOffset), DualCOIN,
the exploration module, torch's RNG and the env with its last observation. Fresh objects
load it and go on for 1,000 updates; every loss, offset and parameter equals the
uninterrupted run's.
"""

from __future__ import annotations

import copy

import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, EGreedyModule, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import make_trigger
from torchrl_coin.envs import BridgeEnv

GAMMA = 0.99
FRAMES_PER_BATCH = 10
#: converged-trigger settings that measure every 50 frames after 100 updates
TRIGGER = {"min_updates": 100, "check_every": 50, "recent": 100}


def _build(seed: int = 0):
    torch.manual_seed(seed)
    env = TransformedEnv(
        BridgeEnv(7, step_reward=0.25, seed=seed), Compose(StepCounter(20), RewardSum())
    )
    qnet = QValueActor(
        MLP(in_features=28, out_features=4, num_cells=[16]),
        in_keys=["observation"],
        spec=env.action_spec,
    )
    explore = EGreedyModule(env.action_spec, eps_init=0.5, eps_end=0.05, annealing_num_steps=500)
    offset = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    buffer = ReplayBuffer(storage=LazyTensorStorage(5_000), batch_size=16, transform=offset)
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    coin = DualCOIN.from_loss(loss, buffer, trigger=make_trigger("converged", **dict(TRIGGER)))
    parts = {
        "env": env,
        "policy": TensorDictSequential(qnet, explore),
        "explore": explore,
        "buffer": buffer,
        "loss": loss,
        "coin": coin,
        "target": SoftUpdate(loss, tau=0.05),
        "optim": torch.optim.Adam(loss.parameters(), lr=1e-3),
        "carry": env.reset(),
    }
    return parts


def _run(parts, num_updates: int, log: list) -> None:
    """The quick start's loop until ``num_updates`` more gradient steps were made."""
    env, buffer, coin, loss = parts["env"], parts["buffer"], parts["coin"], parts["loss"]
    done_updates = 0
    while done_updates < num_updates:
        frames = []
        carry = parts["carry"]
        with torch.no_grad():
            for _ in range(FRAMES_PER_BATCH):
                step, carry = env.step_and_maybe_reset(parts["policy"](carry))
                frames.append(step)
        parts["carry"] = carry
        batch = torch.stack(frames)
        coin.observe(batch)
        parts["explore"].step(batch.numel())
        buffer.extend(batch)
        if len(buffer) < 100:
            continue
        for _ in range(batch.numel()):
            sample = buffer.sample()
            value = loss(sample)["loss"]
            parts["optim"].zero_grad()
            value.backward()
            parts["optim"].step()
            parts["target"].step()
            coin.observe_loss(sample)
            log.append((value.detach().clone(), coin.offset))
            done_updates += 1
        coin.step()


def _checkpoint(parts) -> dict:
    return copy.deepcopy(
        {
            "loss": parts["loss"].state_dict(),
            "optim": parts["optim"].state_dict(),
            "buffer": parts["buffer"].state_dict(),
            "coin": parts["coin"].state_dict(),
            "explore": parts["explore"].state_dict(),
            "rng": torch.get_rng_state(),
            # the env is not COIN's: its state travels as the env itself
            "env": parts["env"],
            "carry": parts["carry"],
        }
    )


def _restore(state: dict):
    parts = _build(seed=1)  # fresh objects: other weights, other RNG, then the checkpoint
    parts["loss"].load_state_dict(state["loss"])
    parts["optim"].load_state_dict(state["optim"])
    parts["buffer"].load_state_dict(state["buffer"])
    parts["coin"].load_state_dict(state["coin"])
    parts["explore"].load_state_dict(state["explore"])
    parts["env"], parts["carry"] = state["env"], state["carry"]
    torch.set_rng_state(state["rng"])
    return parts


def test_a_resumed_run_continues_bit_for_bit():
    first = _build()
    before: list = []
    _run(first, 300, before)
    state = _checkpoint(first)
    checks_at_resume = first["coin"].meter.next_check
    straight: list = []
    _run(first, 1_000, straight)

    resumed = _restore(state)
    again: list = []
    _run(resumed, 1_000, again)

    assert len(again) == len(straight) >= 1_000
    for (l1, b1), (l2, b2) in zip(straight, again):
        assert torch.equal(l1, l2) and b1 == b2
    for (n1, p1), (n2, p2) in zip(
        first["loss"].state_dict().items(), resumed["loss"].state_dict().items()
    ):
        assert n1 == n2 and torch.equal(p1, p2), n1
    for k, v in first["buffer"].transform[0].state_dict().items():
        assert torch.equal(v, resumed["buffer"].transform[0].state_dict()[k]), k
    coin_a, coin_b = first["coin"], resumed["coin"]
    assert coin_a.metrics() == coin_b.metrics()
    # the converged trigger measured after the resume (every 50 frames), on both runs alike
    assert coin_b.meter.next_check > checks_at_resume
    assert coin_b.trigger.updates > 300
    assert coin_a.offset >= 0.5  # the median start (0.25 per step) floored at 0.5
