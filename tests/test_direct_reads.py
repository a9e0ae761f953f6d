"""The direct reads of plain batches (``RewardOffset`` on sample and write, the controller's
``observe``) give what the general reads give: the same shifted rewards, statistics and
signals, and the same errors."""

from __future__ import annotations

import pytest
import torch
from _offset_batches import collected, dqn_loss, transitions
from tensordict import LazyStackedTensorDict, TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import _dual_signals
from torchrl_coin.coin._batch_reads import plain_signals

GAMMA = 0.9


def _batch(seed: int, n: int = 12) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    rewards = torch.randn(n, generator=g).tolist()
    return transitions(rewards, (torch.rand(n, generator=g) < 0.3).tolist())


def _lazy(td: TensorDict) -> LazyStackedTensorDict:
    """The same transitions as a lazy stack: a batch the direct reads do not take."""
    return LazyStackedTensorDict.lazy_stack(list(td.unbind(0)), 0)


def _offset() -> RewardOffset:
    return RewardOffset(0.7, gamma=GAMMA)


@pytest.mark.parametrize("terminal", ["capped", "closed-form", "plain"])
def test_a_sampled_plain_batch_is_shifted_as_a_lazy_stack_is(terminal):
    t = RewardOffset(0.7, terminal=terminal, gamma=GAMMA)
    t.observe_rewards(torch.tensor([0.5, 2.0]), torch.tensor([False, False]))
    batch = _batch(0)
    assert t._plain_transition(batch) is not None  # the direct reads apply
    assert t._plain_transition(_lazy(batch)) is None  # the general ones
    direct = t(batch.clone()).get(("next", "reward"))
    general = t(_lazy(batch)).get(("next", "reward"))
    assert torch.equal(direct, general)
    assert torch.equal(direct, t.shift(batch["next", "reward"], batch["next", "terminated"]))


def test_an_out_key_gets_the_shift_and_the_raw_reward_stays():
    t = RewardOffset(0.7, gamma=GAMMA, out_keys=["shifted"])
    batch = _batch(1)
    out = t(batch.clone())
    assert torch.equal(out["next", "reward"], batch["next", "reward"])
    assert torch.equal(out["next", "shifted"], t(_lazy(batch))["next", "shifted"])


def test_a_missing_key_raises_as_the_general_reads_do():
    t = _offset()
    batch = _batch(2)
    del batch["next", "terminated"]
    with pytest.raises(KeyError, match="terminal flag"):
        t(batch)
    batch = _batch(2)
    del batch["next", "reward"]
    with pytest.raises(KeyError, match="reward key"):
        t(batch)


def test_a_locked_batch_refuses_the_shift():
    batch = _batch(3).lock_()
    with pytest.raises(RuntimeError):
        _offset()(batch)


def test_writes_of_plain_and_lazy_batches_gather_the_same_statistics():
    plain, lazy = _offset(), _offset()
    rb_plain = ReplayBuffer(storage=LazyTensorStorage(100), transform=plain)
    rb_lazy = ReplayBuffer(storage=LazyTensorStorage(100), transform=lazy)
    for seed in range(6):
        for n in (1, 5):
            batch = _batch(seed, n)
            rb_plain.extend(batch)
            rb_lazy.extend(_lazy(batch))
    for name, value in plain.state_dict().items():
        assert torch.equal(value, lazy.state_dict()[name]), name
    assert float(plain.step_reward_cap) > 0.0  # the statistics moved


def _collected(seed: int, n: int) -> TensorDict:
    return collected(n, torch.Generator().manual_seed(seed))


def _controller() -> DualCOIN:
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=_offset())
    return DualCOIN.from_loss(dqn_loss(GAMMA), rb)


def test_observe_reads_plain_and_lazy_batches_alike():
    plain, lazy = _controller(), _controller()
    for seed in range(8):
        batch = _collected(seed, 1 + seed % 3)
        names = plain.signals._plain_names
        assert plain_signals(names, batch, True) is not None
        assert plain_signals(names, _lazy(batch), True) is None
        plain.observe(batch)
        lazy.observe(_lazy(batch))
    assert plain.episodes == lazy.episodes > 0
    assert plain.signals.state_dict() == lazy.signals.state_dict()
    assert plain.trigger.state_dict() == lazy.trigger.state_dict()


def test_observe_of_a_plain_batch_without_returns_says_what_to_add():
    batch = _collected(0, 2)
    del batch["next", "episode_reward"]
    with pytest.raises(KeyError, match="RewardSum"):
        _controller().observe(batch)


def _frames_of(seed: int, sizes: list[int]) -> list[TensorDict]:
    whole = _collected(seed, sum(sizes))
    out, start = [], 0
    for n in sizes:
        out.append(whole[start : start + n].clone())
        start += n
    return out


@pytest.mark.parametrize("sizes", [[1] * 12, [1, 1, 3, 1, 2, 1, 1, 2]])
def test_one_frame_batches_kept_on_the_host_fold_as_tensor_copies_do(sizes):
    host, copies = _controller(), _controller()
    for batch in _frames_of(4, sizes):
        host.observe(batch)
    for batch in _frames_of(4, [2] * 6):  # the same frames, two per batch: tensor copies
        copies.observe(batch)
    assert host.signals.pending_frames == copies.signals.pending_frames == 12
    assert host.episodes == copies.episodes > 0
    assert host.trigger.state_dict() == copies.trigger.state_dict()
    assert host.scale.state_dict() == copies.scale.state_dict()


def test_a_one_frame_batch_is_kept_alike_read_directly_and_through_the_general_reads(
    monkeypatch,
):
    direct, general = _controller(), _controller()
    frames = _frames_of(7, [1] * 10)

    def not_reached(*args):
        pytest.fail("a plain one-frame batch went past the direct read")

    with monkeypatch.context() as patch:  # the general path's checks
        patch.setattr(_dual_signals.HostFrames, "applies", staticmethod(not_reached))
        patch.setattr(_dual_signals.SignalTracker, "_get", not_reached)
        for batch in frames:
            direct.observe(batch)
    for batch in frames:
        general.observe(_lazy(batch))  # a lazy stack: the general reads, then the host
    assert direct.signals._host.values == general.signals._host.values
    assert len(direct.signals._host) == 10
    assert direct.episodes == general.episodes > 0
    assert direct.signals.state_dict() == general.signals.state_dict()
    assert direct.trigger.state_dict() == general.trigger.state_dict()
    assert direct.scale.state_dict() == general.scale.state_dict()


def test_a_non_finite_reward_kept_on_the_host_names_its_frame():
    coin = _controller()
    frames = _frames_of(5, [1] * 6)
    frames[4]["next", "reward"] = torch.full((1, 1), float("nan"))
    for batch in frames:
        coin.observe(batch)
    with pytest.raises(ValueError, match="at frame 4"):
        coin.signals.fold()


def test_one_frame_batches_of_another_dtype_keep_their_dtype():
    coin = _controller()
    frames = _frames_of(6, [1] * 4)
    frames[2]["next", "reward"] = frames[2]["next", "reward"].double()
    for batch in frames:
        coin.observe(batch)
    # a change of dtype makes the frames kept so far one batch: two, then one
    assert [p[0].dtype for p in coin.signals._pending] == [torch.float32, torch.float64]
    assert len(coin.signals._host) == 1
    coin.signals.fold()
    assert coin.signals.pending_frames == 0 and not coin.signals._host


def test_one_frame_writes_after_the_median_sample_fills_keep_raising_the_ending_floor():
    from torchrl_coin.transforms._step_cap import CAP_SAMPLE

    g = torch.Generator().manual_seed(11)
    n = CAP_SAMPLE + 2500  # full once it holds 10,000 (about 10,500 writes, 5% endings)
    rewards = torch.randn(n, 1, generator=g)
    ended = torch.rand(n, 1, generator=g) < 0.05
    # after the sample is full: larger endings, a NaN and an infinite one (both skipped)
    late = torch.arange(CAP_SAMPLE + 1500, n, 50)
    rewards[late] = torch.arange(len(late), dtype=torch.float32).unsqueeze(-1) + 3.0
    ended[late] = True
    rewards[late[2]], rewards[late[5]] = float("nan"), float("inf")
    one, batched = _offset(), _offset()
    for i in range(n):
        one.observe_rewards(rewards[i : i + 1], ended[i : i + 1])
        if i == late[0] - 1:
            assert one._cap_full  # the later writes take the full sample's path
    for start in range(0, n, 100):
        batched.observe_rewards(rewards[start : start + 100], ended[start : start + 100])
    assert one._cap_full and batched._cap_full
    assert float(one.ending_reward_max) == float(rewards[late[-1]]) > 3.0
    for key, value in batched.state_dict().items():
        assert torch.equal(one.state_dict()[key], value), key
