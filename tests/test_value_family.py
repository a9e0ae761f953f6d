"""COIN across TorchRL's value-based family: n-step returns, Double DQN, prioritized replay, C51."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    LazyTensorStorage,
    OneHot,
    ReplayBuffer,
    TensorDictPrioritizedReplayBuffer,
)
from torchrl.envs import Compose, MultiStepTransform
from torchrl.modules import MLP, DistributionalQValueActor, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import ScheduleTrigger

GAMMA = 0.9


def trajectory(T=12, terminal_at=(5,), truncated_at=(11,)):
    term = torch.zeros(T, 1, dtype=torch.bool)
    trunc = torch.zeros(T, 1, dtype=torch.bool)
    for i in terminal_at:
        term[i] = True
    for i in truncated_at:
        trunc[i] = True
    gen = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "observation": torch.arange(T, dtype=torch.float32).unsqueeze(-1),
            "action": torch.nn.functional.one_hot(torch.randint(2, (T,), generator=gen), 2),
            "next": {
                "observation": torch.arange(1, T + 1, dtype=torch.float32).unsqueeze(-1),
                "reward": torch.randn(T, 1, generator=gen),
                "terminated": term,
                "truncated": trunc,
                "done": term | trunc,
            },
        },
        batch_size=[T],
    )


@pytest.mark.parametrize("terminal_correction", [False, True])
def test_n_step_offset_equals_discounted_sum_of_one_step_offsets(terminal_correction):
    n, B = 3, 0.7
    offset = RewardOffset(
        B, terminal="closed-form" if terminal_correction else "plain", gamma=GAMMA
    )
    rb = ReplayBuffer(
        storage=LazyTensorStorage(100),
        transform=Compose(MultiStepTransform(n_steps=n, gamma=GAMMA), offset),
    )
    traj = trajectory()
    rb.extend(traj)
    rb.extend(trajectory())  # flushes the n-step window of the first one
    data = offset(rb.storage[torch.arange(len(rb))].clone())
    one_step = RewardOffset(
        B, terminal="closed-form" if terminal_correction else "plain", gamma=GAMMA
    )(traj.clone())
    r1 = one_step["next", "reward"].squeeze(-1)
    done = traj["next", "done"].squeeze(-1)
    checked = 0
    for t in range(traj.shape[0]):
        k = int(data["steps_to_next_obs"][t])
        window = list(range(t, t + k))
        assert k == n or done[window[-1]], "TorchRL cuts a window only at an episode end"
        expected = sum(GAMMA**i * float(r1[t + i]) for i in range(k))
        if terminal_correction and bool(traj["next", "terminated"][window[-1]]) and t != window[-1]:
            # TorchRL's MultiStepTransform keeps the *first* step's terminated flag, so the
            # loss bootstraps there; the offset follows the loss (no absorbing-state term)
            expected += GAMMA ** (k - 1) * GAMMA * B / (1 - GAMMA)
        assert float(data["next", "reward"][t]) == pytest.approx(expected, abs=1e-5)
        checked += 1
    assert checked == traj.shape[0]


def test_n_step_needs_gamma():
    td = trajectory()
    td["steps_to_next_obs"] = torch.full((td.shape[0],), 2)
    with pytest.raises(ValueError, match="gamma"):
        RewardOffset(0.5, terminal="plain")(td)


def make_qnet():
    qnet = QValueActor(MLP(out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2))
    qnet(trajectory()[:1])
    return qnet


def test_double_dqn_targets_use_the_shifted_reward():
    qnet = make_qnet()
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True, double_dqn=True)
    loss.make_value_estimator(gamma=GAMMA)
    offset = RewardOffset(0.0, terminal="closed-form", gamma=GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=12, transform=offset)
    rb.extend(trajectory())
    batch = rb.storage[torch.arange(12)]
    l0 = loss(offset(batch.clone()))["loss"]
    offset.offset.fill_(1.0)
    shifted = offset(batch.clone())
    l1 = loss(shifted)["loss"]
    assert torch.isfinite(l0) and torch.isfinite(l1) and not torch.isclose(l0, l1)
    # the target moves by exactly the reward change (bootstrap part unchanged)
    with torch.no_grad():
        t0 = loss.value_estimator.value_estimate(
            offset(batch.clone()).clone(), target_params=loss.target_value_network_params
        )
        offset.offset.fill_(0.0)
        t_raw = loss.value_estimator.value_estimate(
            offset(batch.clone()).clone(), target_params=loss.target_value_network_params
        )
    dr = shifted["next", "reward"] - batch["next", "reward"]
    torch.testing.assert_close(t0 - t_raw, dr, rtol=0, atol=1e-5)


def _per_available() -> bool:
    try:
        TensorDictPrioritizedReplayBuffer(alpha=0.6, beta=0.4, storage=LazyTensorStorage(2))
    except RuntimeError:
        return False
    return True


@pytest.mark.skipif(
    not _per_available(),
    reason="torchrl's C++ segment trees (prioritized replay) do not load with this torch build",
)
def test_prioritized_replay_with_coin():
    qnet = make_qnet()
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    offset = RewardOffset(terminal="closed-form", gamma=GAMMA)
    rb = TensorDictPrioritizedReplayBuffer(
        alpha=0.6, beta=0.4, storage=LazyTensorStorage(100), batch_size=8, transform=offset
    )
    coin = DualCOIN(
        offset,
        qnet,
        rb,
        gamma=GAMMA,
        trigger=ScheduleTrigger(1),
        bonus_rule="reference",
        start=None,
    )
    traj = trajectory()
    traj["next", "episode_reward"] = torch.zeros(12, 1)
    coin.observe(traj)
    rb.extend(traj)
    raw = rb.storage[torch.arange(12)]["next", "reward"].clone()
    sample = rb.sample()
    loss(sample)
    rb.update_tensordict_priority(sample)  # priorities from the shifted TD errors
    b = coin.step()
    assert b is not None and b > 0
    # the storage keeps raw rewards; the next sample sees the raised offset
    assert torch.equal(rb.storage[torch.arange(12)]["next", "reward"], raw)
    after, info = rb.sample(return_info=True)
    expected = offset.shift(raw, rb.storage[torch.arange(12)]["next", "terminated"])[info["index"]]
    torch.testing.assert_close(after["next", "reward"], expected)


def test_distributional_networks_are_rejected():
    support = torch.linspace(-10, 10, 11)
    net = DistributionalQValueActor(
        MLP(out_features=(11, 2), num_cells=[8]),
        in_keys=["observation"],
        spec=OneHot(2),
        support=support,
    )
    with pytest.raises(ValueError, match="DQNLoss"):
        DualCOIN(
            RewardOffset(terminal="plain"),
            net,
            ReplayBuffer(storage=LazyTensorStorage(10)),
            gamma=0.9,
            trigger="one-shot",
            bonus_rule="reference",
            start=None,
        )
