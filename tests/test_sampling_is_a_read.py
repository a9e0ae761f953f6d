"""Sampling is a read: a RewardOffset gathers its statistics where data is written.

``terminal="capped"`` learns the cap ``c`` (with ``cap="median"``, the median of the first
10,000 non-terminal rewards) and the ending floor's largest terminal reward from the task.
In a replay buffer they come from ``extend`` / ``add`` (the transform's inverse), in an
env from the step; a sample, however often and however drawn, changes no buffer.
"""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer, TensorDictReplayBuffer
from torchrl.envs import Compose, ExcludeTransform, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.envs import BridgeEnv
from torchrl_coin.replay import prioritized_sampler

GAMMA = 0.99


def _recommended(offset: float = 0.0) -> RewardOffset:
    return RewardOffset(offset, terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)


def _frames(n: int, seed: int = 0) -> TensorDict:
    """``n`` collected frames: rewards 0..4 per step, every fifth frame ends with 7."""
    g = torch.Generator().manual_seed(seed)
    reward = torch.randint(0, 5, (n, 1), generator=g).float()
    terminated = torch.zeros(n, 1, dtype=torch.bool)
    terminated[4::5] = True
    reward[terminated] = 7.0
    return TensorDict(
        {
            "observation": torch.randn(n, 3, generator=g),
            "next": {"reward": reward, "terminated": terminated, "done": terminated.clone()},
        },
        batch_size=[n],
    )


def _state(t: RewardOffset) -> dict:
    return {k: v.clone() for k, v in t.state_dict().items()}


def _assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def _buffers():
    """(name, buffer, offset) for a plain buffer, a tensordict buffer with a Compose, and a
    prioritized one."""
    plain = _recommended(0.5)
    yield "ReplayBuffer", ReplayBuffer(storage=LazyTensorStorage(100), transform=plain), plain
    composed = _recommended(0.5)
    td = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100), transform=Compose(ExcludeTransform("unused"), composed)
    )
    yield "TensorDictReplayBuffer+Compose", td, composed
    prio = _recommended(0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the pure-torch fallback says so once
        sampler = prioritized_sampler(100, alpha=0.6, beta=0.4)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), sampler=sampler, transform=prio)
    yield "prioritized", rb, prio


@pytest.mark.parametrize("which", range(3))
def test_a_hundred_samples_leave_every_buffer_of_the_transform_as_it_was(which):
    name, rb, offset = list(_buffers())[which]
    rb.extend(_frames(40))
    before = _state(offset)
    assert float(offset.step_reward_cap) > 0 and float(offset.ending_reward_max) == 7.0
    assert int(offset.cap_sample_count) == 32  # the 32 non-terminal frames written, once each
    first = rb.sample(16)
    for _ in range(100):
        rb.sample(16)
    _assert_same_state(before, _state(offset))
    # the sample was shifted all the same, and the storage keeps the raw rewards
    index = first.get("index", None)
    if index is not None:  # the tensordict buffers say where each sampled frame came from
        raw = rb.storage[index]["next", "reward"]
        assert torch.all(first["next", "reward"] < raw), name


def test_the_same_rewards_sampled_again_do_not_enter_the_median_again():
    """The sample was once fed by sampled batches: three samples of the same 32 rewards
    counted 96. Now it holds what was written, and the median is of those."""
    offset = _recommended()
    rb = ReplayBuffer(storage=LazyTensorStorage(32), batch_size=32, transform=offset)
    rewards = torch.arange(32.0).reshape(32, 1)
    data = TensorDict(
        {"next": {"reward": rewards, "terminated": torch.zeros(32, 1, dtype=torch.bool)}}, [32]
    )
    rb.extend(data)
    for _ in range(3):
        rb.sample()
    assert int(offset.cap_sample_count) == 32
    assert float(offset.step_reward_cap) == 15.0  # torch.median's lower middle of 0..31
    assert offset.median_step_reward() == 15.0


def test_add_writes_one_transition_and_a_sample_of_it_changes_nothing():
    offset = _recommended()
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=offset)
    rb.add(_frames(5)[4])  # an ending of 7
    rb.add(_frames(5)[0])
    assert float(offset.ending_reward_max) == 7.0 and int(offset.cap_sample_count) == 1
    before = _state(offset)
    rb.sample(4)
    _assert_same_state(before, _state(offset))


def test_the_written_data_is_stored_unchanged():
    offset = _recommended()
    rb = ReplayBuffer(storage=LazyTensorStorage(50), transform=offset)
    data = _frames(20)
    rb.extend(data)
    assert torch.equal(rb.storage[torch.arange(20)]["next", "reward"], data["next", "reward"])


def test_writes_with_missing_keys_raise_before_any_state_changes():
    offset = _recommended()
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=offset)
    before = _state(offset)
    with pytest.raises(KeyError, match="terminal flag"):
        rb.extend(TensorDict({"next": {"reward": torch.ones(3, 1)}}, [3]))
    _assert_same_state(before, _state(offset))
    assert len(rb) == 0


def test_n_step_rewards_written_count_as_their_per_step_reward():
    offset = _recommended()
    data = TensorDict(
        {
            "next": {
                "reward": torch.tensor([[2.0 * (1 + GAMMA)]]),
                "terminated": torch.zeros(1, 1, dtype=torch.bool),
            },
            "steps_to_next_obs": torch.tensor([[2]]),
        },
        [1],
    )
    ReplayBuffer(storage=LazyTensorStorage(4), transform=offset).extend(data)
    assert float(offset.step_reward_cap) == pytest.approx(2.0, rel=1e-5)


def test_in_an_env_the_step_is_the_write_and_rollouts_are_not_counted_twice():
    offset = _recommended()
    env = TransformedEnv(BridgeEnv(7, step_reward=0.25, seed=0), offset)
    env.rollout(12, break_when_any_done=False)
    count = int(offset.cap_sample_count)
    assert 0 < count <= 12
    assert float(offset.step_reward_cap) == 0.25


def test_dual_coin_reads_the_transform_median_and_keeps_none_of_its_own():
    """One median per run: the recommended configuration's start reads the transform's."""
    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    offset = _recommended()
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=offset)
    coin = DualCOIN.from_loss(loss, rb)  # the defaults: start_basis="median"
    assert coin.scale.sample_size == 0 and coin.scale.nonterminal_sample == []
    rb.extend(_frames(40))
    assert coin.scale.median_nonterminal_reward == offset.median_step_reward()
    coin.observe_loss()
    coin.step()
    assert coin.offset == pytest.approx(max(offset.median_step_reward(), 0.5))


def test_the_median_sample_stops_at_its_size_and_writes_then_skip_it():
    from torchrl_coin.transforms._step_cap import CAP_SAMPLE

    t = RewardOffset(0.5, terminal="capped", cap="median", ending_floor=False, gamma=0.9)
    first = torch.arange(CAP_SAMPLE, dtype=torch.float32) % 7  # median 3
    for chunk in first.split(1000):
        t.observe_rewards(chunk, terminated=torch.zeros_like(chunk, dtype=torch.bool))
    assert int(t.cap_sample_count) == CAP_SAMPLE and float(t.step_reward_cap) == 3.0
    later = torch.full((5000,), 100.0)  # after the sample is full nothing moves the cap
    for chunk in later.split(500):
        t.observe_rewards(chunk, terminated=torch.zeros_like(chunk, dtype=torch.bool))
    assert t._cap_full and float(t.step_reward_cap) == 3.0
    # a loaded transform reads whether its sample is full once, at its next write
    u = RewardOffset(0.5, terminal="capped", cap="median", ending_floor=False, gamma=0.9)
    u.load_state_dict(t.state_dict())
    assert not u._cap_full
    u.observe_rewards(torch.ones(3), terminated=torch.zeros(3, dtype=torch.bool))
    assert u._cap_full and float(u.step_reward_cap) == 3.0
