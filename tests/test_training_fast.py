"""The fast paths of the DQN loop give what the plain TorchRL path gives."""

from __future__ import annotations

import warnings

import pytest
import torch
from _versions import NEEDS_TENSORDICT_015
from tensordict import TensorDict
from torchrl.data import Categorical, LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin import RewardOffset
from torchrl_coin._compat import storage_data
from torchrl_coin.coin import ScheduleTrigger
from torchrl_coin.training import DQNConfig, PolyakUpdate, train_dqn
from torchrl_coin.training.buffer import minibatches, stored_keys

warnings.filterwarnings("ignore", message="No target network updater")


def _actor(spec, obs_dim=4, seed=0):
    torch.manual_seed(seed)
    mlp = MLP(in_features=obs_dim, out_features=spec.space.n, num_cells=[16, 16])
    return QValueActor(mlp, in_keys=["observation"], spec=spec)


def _batch(spec, n=32, obs_dim=4, seed=1):
    g = torch.Generator().manual_seed(seed)
    terminated = torch.rand(n, 1, generator=g) < 0.3
    truncated = (torch.rand(n, 1, generator=g) < 0.2) & ~terminated
    if isinstance(spec, OneHot):
        action = torch.nn.functional.one_hot(
            torch.randint(spec.space.n, (n,), generator=g), spec.space.n
        )
    else:
        action = torch.randint(spec.space.n, (n,), generator=g)
    return TensorDict(
        {
            "observation": torch.randn(n, obs_dim, generator=g),
            "action": action,
            "next": {
                "observation": torch.randn(n, obs_dim, generator=g),
                "reward": torch.randn(n, 1, generator=g),
                "terminated": terminated,
                "done": terminated | truncated,
            },
        },
        batch_size=[n],
    )


def _loss(spec, gamma=0.97):
    loss = DQNLoss(_actor(spec), action_space=spec, delay_value=True)
    loss.make_value_estimator(gamma=gamma)
    # make target != online, so a mix-up would show
    torch.manual_seed(3)
    with torch.no_grad():
        for p in loss.value_network_params.values(True, True):
            p.add_(0.1 * torch.randn_like(p))
    return loss


def _targets(loss):
    return [t.clone() for t in loss.target_value_network_params.values(True, True)]


def test_polyak_update_is_soft_update_tensor_for_tensor():
    spec = OneHot(2)
    a, b = _loss(spec), _loss(spec)
    soft, polyak = SoftUpdate(a, tau=0.3), PolyakUpdate(b, tau=0.3)
    for _ in range(3):
        soft.step()
        polyak.step()
        for x, y in zip(_targets(a), _targets(b)):
            torch.testing.assert_close(x, y, rtol=0, atol=0)
    assert polyak.state_dict() == soft.state_dict()


@pytest.mark.parametrize(
    "new_tensors",
    [False, pytest.param(True, marks=NEEDS_TENSORDICT_015)],
    ids=["converted-in-place", "replaced"],
)
def test_polyak_update_follows_the_loss_through_to_and_load_state_dict(new_tensors):
    spec = OneHot(2)
    loss = _loss(spec)
    update = PolyakUpdate(loss, tau=0.5)
    update.step()  # the update has met the loss's tensors once
    # .to() converts tensors in place where it can; "replaced": new tensors, as a move
    # to another kind of device does, which an update holding the old ones would miss
    before = torch.__future__.get_overwrite_module_params_on_conversion()
    torch.__future__.set_overwrite_module_params_on_conversion(new_tensors)
    try:
        loss.to(torch.float64)
    finally:
        torch.__future__.set_overwrite_module_params_on_conversion(before)
    with torch.no_grad():
        loss.target_value_network_params.apply(lambda t: t.zero_())
    update.step()
    for src, dst in zip(
        loss.value_network_params.values(True, True),
        loss.target_value_network_params.values(True, True),
    ):
        assert dst.dtype == torch.float64
        torch.testing.assert_close(dst, 0.5 * src.detach())
    other = _loss(spec, gamma=0.5).to(torch.float64)
    loss.load_state_dict(other.state_dict())
    update.step()
    assert all(t.abs().sum() > 0 for t in _targets(loss))


@pytest.mark.parametrize("tau", [0.0, 1.5, True, "0.1"])
def test_polyak_update_rejects_a_bad_tau(tau):
    with pytest.raises(ValueError, match="tau must be a number in"):
        PolyakUpdate(_loss(OneHot(2)), tau=tau)


def test_polyak_update_refuses_targets_in_a_graph():
    loss = _loss(OneHot(2))
    update = PolyakUpdate(loss, tau=0.1)
    target = next(iter(loss.target_value_network_params.values(True, True)))
    target.requires_grad_(True)
    with pytest.raises(RuntimeError, match="part of a graph"):
        update.step()


def test_stored_keys_and_split_minibatches_feed_the_loss():
    spec = OneHot(2)
    fast = _loss(spec)
    offset = RewardOffset(0.5, terminal="closed-form", gamma=0.97)
    keys = stored_keys(fast, offset)
    assert set(keys) == {
        "observation",
        "action",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
    }
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=offset)
    data = _batch(spec, n=50)
    rb.extend(data.select(*keys))
    parts = list(minibatches(rb, 3, 8, fast=True))
    assert [p.batch_size for p in parts] == [torch.Size([8])] * 3
    for p in parts:
        raw = p["next", "reward"]
        assert torch.isfinite(fast(p)["loss"])
        assert p["td_error"].shape == (8, 1)
        # the offset was applied once: every reward is a stored reward minus 0.5 (or the
        # terminal-corrected amount), never twice
        stored = data["next", "reward"].reshape(-1)
        shift = 0.5 + p["next", "terminated"].float() * 0.5 * 0.97 / 0.03
        back = (raw + shift).reshape(-1)
        assert all(torch.isclose(stored, v, atol=1e-4).any() for v in back)
    assert list(minibatches(rb, 0, 8, fast=True)) == []


@pytest.mark.parametrize("strategy", ["dual-coin", "egreedy"])
@pytest.mark.slow
def test_train_dqn_fast_and_plain_run(strategy):
    for fast in (True, False):
        res = train_dqn(
            DQNConfig(
                total_steps=300,
                learning_starts=100,
                strategy=strategy,
                fast=fast,
                frames_per_batch=1 if not fast else 4,
                hidden=(16,),
            )
        )
        assert len(res.episode_returns) > 3
        assert res.wall_time > 0


def test_leafwise_storage_matches_lazy_tensor_storage():
    from torchrl_coin.training._fast_buffer import LeafwiseTensorStorage

    spec = OneHot(2)
    plain = ReplayBuffer(storage=LazyTensorStorage(10))
    fast = ReplayBuffer(storage=LeafwiseTensorStorage(10))
    data = _batch(spec, n=40)
    # single frames, a batch that wraps around, then single frames again
    chunks = (
        [data[i : i + 1] for i in range(7)]
        + [data[7:15]]
        + [data[i : i + 1] for i in range(15, 40)]
    )
    for chunk in chunks:
        idx_p, idx_f = plain.extend(chunk), fast.extend(chunk)
        assert torch.equal(idx_p, idx_f)
        assert len(plain) == len(fast)
        n = len(plain)
        assert (storage_data(plain.storage)[:n] == storage_data(fast.storage)[:n]).all()
    idx = torch.randint(10, (16,))
    assert (plain.storage[idx] == fast.storage[idx]).all()
    # a batch with other keys goes through the parent: same outcome either way
    odd = data[:1].exclude("action").set("other", torch.zeros(1, 3))
    outcomes = []
    for rb in (plain, fast):
        try:
            rb.extend(odd.clone())
            outcomes.append(None)
        except Exception as err:
            outcomes.append(type(err))
    assert outcomes[0] == outcomes[1]
    assert (storage_data(plain.storage) == storage_data(fast.storage)).all()
    # a state_dict round trip replaces the stored tensordict: writes still land in it
    fresh = ReplayBuffer(storage=LeafwiseTensorStorage(10))
    fresh.extend(data[:3])
    fresh.load_state_dict(fast.state_dict())
    fresh.extend(data[:1])
    fast.extend(data[:1])
    assert len(fresh) == len(fast) == 10
    assert (storage_data(fresh.storage) == storage_data(fast.storage)).all()


@pytest.mark.parametrize("spec", [OneHot(3), Categorical(3)], ids=["one-hot", "categorical"])
def test_lean_greedy_policy_acts_as_the_actor(spec):
    from torchrl_coin.training._fast import lean_greedy_policy

    actor = _actor(spec)
    lean = lean_greedy_policy(actor)
    obs = TensorDict({"observation": torch.randn(64, 4)}, batch_size=[64])
    assert torch.equal(lean(obs.clone())["action"], actor(obs.clone())["action"])
    one = TensorDict({"observation": torch.randn(4)}, batch_size=[])
    assert torch.equal(lean(one.clone())["action"], actor(one.clone())["action"])
    # shares the weights: an update of the actor changes the lean policy's actions
    with torch.no_grad():
        for p in actor.parameters():
            p.mul_(-1.0)
    assert torch.equal(lean(obs.clone())["action"], actor(obs.clone())["action"])


def _needs_flush_to_zero():
    if not torch.set_flush_denormal(True):  # x86 without SSE3, some other CPUs
        pytest.skip("this CPU has no flush-to-zero mode")
    torch.set_flush_denormal(False)


def test_flush_denormals_sets_and_restores_the_mode():
    from torchrl_coin.training import denormals_flushed, flush_denormals

    _needs_flush_to_zero()
    tiny = torch.tensor(1e-39)  # float32 subnormal
    assert not denormals_flushed() and float(tiny * 1.0) > 0
    with flush_denormals() as on:
        assert on and denormals_flushed() and float(tiny * 1.0) == 0.0
        with flush_denormals(False):  # nested: off inside, back on after
            assert not denormals_flushed()
        assert denormals_flushed()
    assert not denormals_flushed()
    with pytest.raises(RuntimeError), flush_denormals():
        raise RuntimeError("boom")
    assert not denormals_flushed()  # restored on an exception too


@pytest.mark.parametrize("fast", [True, False])
def test_train_dqn_flushes_denormals_on_the_fast_path_only(fast):
    """Adam's decaying moments go subnormal and slow its step 3-4x (denormals.py); the
    fast path flushes them during the run and leaves the caller's mode as it was."""
    from torchrl_coin.training import denormals_flushed

    _needs_flush_to_zero()
    seen = []
    cfg = DQNConfig(
        total_steps=200, learning_starts=100, hidden=(8,), seed=0, fast=fast, eval_every=0
    )
    train_dqn(cfg, on_start=lambda parts: seen.append(denormals_flushed()))
    assert seen == [fast]
    assert not denormals_flushed()
    if not fast:  # the plain path leaves a caller's mode alone
        from torchrl_coin.training import flush_denormals

        seen.clear()
        with flush_denormals():
            train_dqn(cfg, on_start=lambda parts: seen.append(denormals_flushed()))
            assert denormals_flushed()
        assert seen == [True]


@pytest.mark.slow
def test_n_step_run_keeps_only_the_read_keys_with_the_same_result(monkeypatch):
    """With MultiStepTransform the buffer stores the keys the loss, the offset and the
    transform read (not the collector's others): the same run, bit for bit."""
    from torchrl_coin.training import _pipeline

    cfg = DQNConfig(
        total_steps=600,
        learning_starts=100,
        hidden=(16,),
        seed=3,
        n_steps=3,
        double_dqn=True,
        strategy="dual-coin",
        trigger=ScheduleTrigger(100, unit="steps"),
        eval_every=0,
    )
    boxes = []

    def run():
        box = {}
        res = train_dqn(cfg, on_start=box.update)
        boxes.append(box)
        return res

    lean = run()
    monkeypatch.setattr(_pipeline, "stored_keys", lambda *a, **k: None)
    full = run()
    assert lean.episode_returns == full.episode_returns
    assert lean.coin_history == full.coin_history
    for a, b in zip(boxes[0]["loss"].parameters(), boxes[1]["loss"].parameters()):
        assert torch.equal(a, b)
    kept = set(boxes[0]["replay_buffer"].storage[torch.arange(4)].keys(True, True))
    every = set(boxes[1]["replay_buffer"].storage[torch.arange(4)].keys(True, True))
    assert "steps_to_next_obs" in kept and ("next", "episode_reward") not in kept
    assert kept < every


def test_observing_compose_samples_as_compose_and_keeps_forward_hooks():
    from torchrl.envs import Compose

    from torchrl_coin.training._fast_buffer import ObservingCompose

    def filled(transform):
        rb = ReplayBuffer(storage=LazyTensorStorage(16), transform=transform)
        data = TensorDict(
            {
                "observation": torch.arange(8.0).unsqueeze(-1),
                "next": {
                    "reward": torch.arange(8.0).unsqueeze(-1),
                    "terminated": (torch.arange(8) % 3 == 0).unsqueeze(-1),
                },
            },
            batch_size=[8],
        )
        rb.extend(data)
        return rb

    def offset():
        return RewardOffset(0.5, terminal="closed-form", gamma=0.9)

    plain, fast = filled(Compose(offset())), filled(ObservingCompose(offset()))
    idx = torch.arange(8)
    want = plain.transform(plain.storage[idx])
    got = fast.transform(fast.storage[idx])
    assert torch.equal(got["next", "reward"], want["next", "reward"])
    # a hook on the transform still runs: the direct call is only taken without hooks
    seen = []
    inner = fast.transform[0]
    handle = inner.register_forward_hook(lambda m, i, o: seen.append(m))
    fast.sample(4)
    handle.remove()
    assert seen == [inner]
    fast.sample(4)
    assert seen == [inner]


def test_observing_compose_calls_its_transforms_in_compose_order():
    from torchrl.envs import Compose, Transform

    from torchrl_coin.training._fast_buffer import ObservingCompose

    calls = []

    class Recorder(Transform):
        def __init__(self, name):
            super().__init__()
            self.name = name

        def forward(self, tensordict):
            calls.append(("forward", self.name))
            return tensordict

        def _inv_call(self, tensordict):
            calls.append(("inv", self.name))
            return tensordict

    orders = []
    for compose in (Compose, ObservingCompose):
        calls.clear()
        t = compose(Recorder("a"), Recorder("b"))
        rb = ReplayBuffer(storage=LazyTensorStorage(8), transform=t)
        rb.extend(TensorDict({"x": torch.zeros(2, 1)}, batch_size=[2]))
        rb.sample(2)
        orders.append((len(t), list(calls)))
    assert orders[0] == orders[1]
    assert orders[1] == (2, [("inv", "b"), ("inv", "a"), ("forward", "a"), ("forward", "b")])


def test_observing_compose_gathers_the_offset_statistics_as_compose():
    # the buffer's write path reaches RewardOffset directly (no check for an env around
    # it); the sample, count, cap and ending floor end up as through TorchRL's Compose
    from torchrl.envs import Compose

    from torchrl_coin.training._fast_buffer import ObservingCompose

    g = torch.Generator().manual_seed(5)
    frames = [
        TensorDict(
            {
                "observation": torch.randn(1, 2, generator=g),
                "next": {
                    "reward": torch.randn(1, 1, generator=g).round(decimals=1),
                    "terminated": torch.rand(1, 1, generator=g) < 0.1,
                },
            },
            batch_size=[1],
        )
        for _ in range(300)
    ]
    offsets = []
    for compose in (Compose, ObservingCompose):
        offset = RewardOffset(0.5, gamma=0.9)
        rb = ReplayBuffer(storage=LazyTensorStorage(512), transform=compose(offset))
        for i, frame in enumerate(frames):
            # now and then two frames at once: the general write path
            rb.extend(frame if i % 7 else torch.cat([frames[i - 1], frame]))
        offsets.append(offset)
    want, got = (o.state_dict() for o in offsets)
    assert int(got["cap_sample_count"]) > 250
    assert want.keys() == got.keys()
    for key in want:
        assert torch.equal(want[key], got[key]), key


def test_observing_compose_refuses_an_env():
    from torchrl.envs import TransformedEnv

    from torchrl_coin.envs import BridgeEnv
    from torchrl_coin.training._fast_buffer import ObservingCompose

    with pytest.raises(ValueError, match="replay buffer's Compose"):
        TransformedEnv(BridgeEnv(), ObservingCompose(RewardOffset(0.5, gamma=0.9)))


def _offset_frames(n: int = 40) -> TensorDict:
    return TensorDict(
        {
            "observation": torch.arange(float(n)).unsqueeze(-1),
            "next": {
                "reward": torch.linspace(-1.0, 2.0, n).unsqueeze(-1),
                "terminated": (torch.arange(n) % 7 == 0).unsqueeze(-1),
            },
        },
        batch_size=[n],
    )


def _direct_and_plain(transform_of):
    from torchrl_coin.training._fast_buffer import (
        DirectSampleReplayBuffer,
        LeafwiseTensorStorage,
        ObservingCompose,
    )

    def filled(cls):
        t = transform_of()
        rb = cls(
            storage=LeafwiseTensorStorage(64),
            transform=None if t is None else ObservingCompose(t),
        )
        frames = _offset_frames()
        for i in range(0, 40, 8):  # written a few frames at a time, as a collector does
            rb.extend(frames[i : i + 8])
        return rb

    return filled(DirectSampleReplayBuffer), filled(ReplayBuffer)


def _calls_through_replay_buffer(monkeypatch, method: str) -> list:
    """The buffers that call ``ReplayBuffer.<method>`` from now on, one entry a call."""
    parent = getattr(ReplayBuffer, method)
    calls = []

    def counted(self, *args, **kwargs):
        calls.append(self)
        return parent(self, *args, **kwargs)

    monkeypatch.setattr(ReplayBuffer, method, counted)
    return calls


@pytest.mark.parametrize("with_offset", [True, False])
def test_direct_sample_is_replay_buffer_sample(with_offset, monkeypatch):
    def transform_of():
        return RewardOffset(0.7, gamma=0.9) if with_offset else None

    direct, plain = _direct_and_plain(transform_of)
    parent = _calls_through_replay_buffer(monkeypatch, "sample")
    for seed in range(3):
        torch.manual_seed(seed)
        got, after_got = direct.sample(16), torch.rand(3)
        torch.manual_seed(seed)
        want, after_want = plain.sample(16), torch.rand(3)
        assert set(got.keys(True, True)) == set(want.keys(True, True))
        for key in want.keys(True, True):
            assert torch.equal(got[key], want[key]), key
        assert torch.equal(after_got, after_want)  # the same random numbers drawn
    raw = direct.storage[got["observation"].squeeze(-1).long()]["next", "reward"]
    # with the offset the batch holds the shifted rewards, the storage the raw ones
    assert torch.equal(got["next", "reward"], raw) is not with_offset
    assert direct not in parent  # drawn directly (without a transform too)
    assert direct.stats() == plain.stats()  # the same counts, where TorchRL keeps them
    if "sample_calls" in plain.stats():  # from torchrl 0.15
        assert (plain.stats()["sample_calls"], plain.stats()["samples_returned"]) == (3, 48)


def test_direct_sample_leaves_other_calls_to_replay_buffer(monkeypatch):
    from torchrl.data import SamplerWithoutReplacement

    direct, _ = _direct_and_plain(lambda: RewardOffset(0.7, gamma=0.9))
    parent = _calls_through_replay_buffer(monkeypatch, "sample")
    direct.sample(4)
    assert parent == []  # the direct calls
    out, info = direct.sample(4, return_info=True)
    assert len(parent) == 1 and out.batch_size == (4,) and "index" in info
    direct.set_sampler(SamplerWithoutReplacement())
    direct.sample(4)
    assert len(parent) == 2


def test_direct_sample_unlocks_a_locked_batch_for_its_transform(monkeypatch):
    direct, plain = _direct_and_plain(lambda: RewardOffset(0.7, gamma=0.9))
    for rb in (direct, plain):  # a storage whose reads come locked
        get = rb.storage.get
        monkeypatch.setattr(rb.storage, "get", lambda index, get=get: get(index).lock_())
    torch.manual_seed(0)
    got = direct.sample(8)
    torch.manual_seed(0)
    want = plain.sample(8)
    assert torch.equal(got["next", "reward"], want["next", "reward"])
    assert got.is_locked and want.is_locked  # locked again afterwards, as sample leaves it


def test_recipe_buffer_samples_directly_on_the_fast_path_only():
    from torchrl_coin.training._fast_buffer import DirectSampleReplayBuffer
    from torchrl_coin.training.buffer import make_replay_buffer

    fast = make_replay_buffer(DQNConfig(total_steps=100), [RewardOffset()])
    plain = make_replay_buffer(DQNConfig(total_steps=100, fast=False), [RewardOffset()])
    assert type(fast) is DirectSampleReplayBuffer
    assert type(plain) is ReplayBuffer


def test_direct_samples_leave_the_stored_rewards_raw():
    # the direct path shifts its sampled copy in place: the storage is never that copy
    direct, _ = _direct_and_plain(lambda: RewardOffset(0.7, gamma=0.9))
    stored = direct.storage[torch.arange(40)]["next", "reward"].clone()
    for seed in range(20):
        torch.manual_seed(seed)
        direct.sample(32)
    assert torch.equal(direct.storage[torch.arange(40)]["next", "reward"], stored)


def _sampled(reward: torch.Tensor, terminated: torch.Tensor) -> TensorDict:
    n = reward.shape[0]
    return TensorDict(
        {"observation": torch.zeros(n, 1), "next": {"reward": reward, "terminated": terminated}},
        batch_size=[n],
    )


def test_private_shift_is_forward_bit_for_bit_and_in_place():
    reward = torch.tensor([[0.0], [-0.0], [1.5], [-2.25], [7.0], [3e38], [-0.0]])
    terminated = torch.tensor([[False], [False], [True], [False], [True], [False], [True]])
    for offset in (0.0, 0.7, 2.0):
        t = RewardOffset(offset, gamma=0.9)
        t.observe_rewards(torch.tensor([1.0, 0.5, 4.0]), torch.tensor([False, False, True]))
        want = t.forward(_sampled(reward.clone(), terminated))["next", "reward"]
        batch = _sampled(reward.clone(), terminated)
        held = batch["next", "reward"]
        got = t._forward_private(batch)["next", "reward"]
        assert got is held  # shifted in place: no new tensor
        # the same bits, the sign of a zero included
        assert torch.equal(got.view(torch.int32), want.view(torch.int32)), offset


@pytest.mark.parametrize(
    "build",
    [
        lambda: RewardOffset(0.7, gamma=0.9, out_keys=["shifted"]),  # another key
        lambda: RewardOffset(0.7, terminal="closed-form", gamma=0.9),
        lambda: RewardOffset(0.7, terminal="plain"),
    ],
)
def test_private_shift_leaves_other_cases_to_forward(build):
    reward = torch.tensor([[1.0], [2.0], [3.0]])
    terminated = torch.tensor([[False], [True], [False]])
    want = build().forward(_sampled(reward.clone(), terminated))
    batch = _sampled(reward.clone(), terminated)
    got = build()._forward_private(batch)
    for key in want.keys(True, True):
        assert torch.equal(got[key], want[key]), key
    if got.get(("next", "shifted"), None) is not None:
        assert torch.equal(got["next", "reward"], reward)  # the raw reward stays


def test_private_shift_leaves_a_subclass_forward_in_charge():
    class Doubled(RewardOffset):
        def forward(self, tensordict):
            tensordict = super().forward(tensordict)
            tensordict["next", "reward"] = tensordict["next", "reward"] * 2
            return tensordict

    reward = torch.tensor([[1.0], [2.0]])
    terminated = torch.tensor([[False], [True]])
    want = Doubled(0.5, gamma=0.9).forward(_sampled(reward.clone(), terminated))
    got = Doubled(0.5, gamma=0.9)._forward_private(_sampled(reward.clone(), terminated))
    assert torch.equal(got["next", "reward"], want["next", "reward"])


def _written_buffers(transform_of):
    from torchrl_coin.training._fast_buffer import (
        DirectSampleReplayBuffer,
        LeafwiseTensorStorage,
        ObservingCompose,
    )

    def transform():
        members = transform_of()
        return None if members is None else ObservingCompose(*members)

    return [
        cls(storage=LeafwiseTensorStorage(32), transform=transform())
        for cls in (DirectSampleReplayBuffer, ReplayBuffer)
    ]


@pytest.mark.parametrize("with_offset", [True, False])
def test_direct_write_is_replay_buffer_extend(with_offset, monkeypatch):
    # one frame at a time (the direct write), with some writes of several frames and a
    # wrap-around of the storage: the same indices, contents, statistics and counts
    direct, plain = _written_buffers(
        lambda: [RewardOffset(0.5, gamma=0.9)] if with_offset else None
    )
    parent = _calls_through_replay_buffer(monkeypatch, "extend")
    frames = _offset_frames(40)
    frames["next", "reward"][::5] = -0.0  # zeros of both signs in the median sample
    i = 0
    while i < 40:
        n = 1 if i % 9 else 3
        got, want = direct.extend(frames[i : i + n]), plain.extend(frames[i : i + n])
        assert torch.equal(got, want), i  # the indices written
        i += n
    assert direct not in parent and plain in parent  # written directly
    assert len(direct) == len(plain) == 32
    got, want = (rb.storage[torch.arange(32)] for rb in (direct, plain))
    for key in want.keys(True, True):
        assert torch.equal(got[key].view(torch.uint8), want[key].view(torch.uint8)), key
    assert direct.stats() == plain.stats()
    if not with_offset:
        return
    want, have = (rb.transform[0].state_dict() for rb in (plain, direct))
    assert int(have["cap_sample_count"]) > 20
    for key in want:
        assert torch.equal(want[key], have[key]), key


def test_direct_write_leaves_other_writes_to_replay_buffer(monkeypatch):
    from torchrl.envs import Transform

    class Reads(Transform):  # an inverse of its own, no _observe_written
        def _inv_call(self, tensordict):
            return tensordict

    parent = _calls_through_replay_buffer(monkeypatch, "extend")
    frames = _offset_frames(8)
    direct, _ = _written_buffers(lambda: [RewardOffset(0.5, gamma=0.9)])
    direct.extend(frames[:2])
    assert parent == []  # written directly
    with pytest.raises(NotImplementedError):  # what TorchRL says of this argument
        direct.extend(frames[4:6], update_priority=True)
    other, _ = _written_buffers(lambda: [RewardOffset(0.5, gamma=0.9), Reads()])
    other.extend(frames[:2])
    other.extend(frames[2:4])
    assert len(parent) == 3 and len(other) == 4
    assert int(other.transform[0].cap_sample_count) == sum(
        1 for t in frames[:4]["next", "terminated"].reshape(-1).tolist() if not t
    )
