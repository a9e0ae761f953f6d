"""The fast paths of the DQN loop give what the plain TorchRL path gives."""

from __future__ import annotations

import copy
import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, ValueEstimators

from torchrl_coin import RewardOffset
from torchrl_coin.coin import ScheduleTrigger
from torchrl_coin.training import DQNConfig, PolyakUpdate, train_dqn
from torchrl_coin.training._fast import FastDQNLoss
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


def _pair(spec, gamma=0.97, double_dqn=False):
    actor = _actor(spec)
    kw = {"action_space": spec, "delay_value": True, "double_dqn": double_dqn}
    plain = DQNLoss(copy.deepcopy(actor), **kw)
    fast = FastDQNLoss(copy.deepcopy(actor), **kw)
    for loss in (plain, fast):
        loss.make_value_estimator(gamma=gamma)
    # make target != online, identically in both, so a mix-up would show
    for loss in (plain, fast):
        torch.manual_seed(3)
        with torch.no_grad():
            for p in loss.value_network_params.values(True, True):
                p.add_(0.1 * torch.randn_like(p))
    return plain, fast


def _grads(loss):
    return [p.grad.clone() for p in loss.value_network_params.values(True, True)]


def _with_extras(batch, n_step: bool, weights: bool):
    """Adds what MultiStepTransform (steps_to_next_obs) and a prioritized buffer
    (priority_weight) put in a sampled batch."""
    n = batch.shape[0]
    g = torch.Generator().manual_seed(7)
    if n_step:
        batch.set("steps_to_next_obs", torch.randint(1, 4, (n, 1), generator=g))
    if weights:
        batch.set("priority_weight", torch.rand(n, generator=g) + 0.1)
    return batch


@pytest.mark.parametrize("spec", [OneHot(3), Categorical(3)], ids=["one-hot", "categorical"])
@pytest.mark.parametrize(
    "double_dqn,n_step,weights",
    [
        (False, False, False),
        (True, False, False),
        (False, True, False),
        (False, False, True),
        (True, True, True),
    ],
    ids=["plain", "double", "n-step", "per-weights", "all"],
)
def test_fast_loss_matches_dqn_loss(spec, double_dqn, n_step, weights):
    """Bit-identical to DQNLoss: loss, gradients and td_error, also with double DQN,
    n-step transitions and prioritized-replay weights."""
    plain, fast = _pair(spec, double_dqn=double_dqn)
    assert fast.fast_path_available
    batch_p = _with_extras(_batch(spec), n_step, weights)
    batch_f = _with_extras(_batch(spec), n_step, weights)
    out_p, out_f = plain(batch_p), fast(batch_f)
    assert out_f["loss"].item() > 0
    torch.testing.assert_close(out_f["loss"], out_p["loss"], rtol=0, atol=0)
    torch.testing.assert_close(batch_f["td_error"], batch_p["td_error"], rtol=0, atol=0)
    assert batch_f["td_error"].shape == (32, 1)
    out_p["loss"].backward()
    out_f["loss"].backward()
    for gp, gf in zip(_grads(plain), _grads(fast)):
        assert gf.abs().sum() > 0
        torch.testing.assert_close(gf, gp, rtol=0, atol=0)
    # target parameters got no gradient in either
    for p in fast.target_value_network_params.values(True, True):
        assert p.grad is None


def test_fast_loss_follows_target_updates_and_state_dict():
    spec = OneHot(2)
    plain, fast = _pair(spec)
    up_p, up_f = PolyakUpdate(plain, tau=0.3), PolyakUpdate(fast, tau=0.3)
    up_p.step()
    up_f.step()
    batch = _batch(spec)
    torch.testing.assert_close(fast(batch.clone())["loss"], plain(batch.clone())["loss"])
    # load_state_dict writes the target parameters in place: the shortcut sees it
    fast.load_state_dict(plain.state_dict())
    torch.testing.assert_close(fast(batch.clone())["loss"], plain(batch.clone())["loss"])
    with torch.no_grad():
        fast.target_value_network_params.apply(lambda t: t.zero_())
    b = batch.clone()
    fast(b)
    # zero target net => target is the reward
    online = fast.value_network(b.clone())["action_value"]
    pred = (online * b["action"]).sum(-1, keepdim=True)
    torch.testing.assert_close(b["td_error"], (pred - b["next", "reward"]).pow(2))


def test_fast_loss_falls_back_when_not_plain():
    spec = OneHot(2)
    loss = FastDQNLoss(_actor(spec), action_space=spec, delay_value=False)
    loss.make_value_estimator(gamma=0.9)
    assert not loss.fast_path_available  # no target network: DQNLoss.forward
    loss = FastDQNLoss(_actor(spec), action_space=spec, delay_value=True)
    loss.make_value_estimator(ValueEstimators.TD1, gamma=0.9)
    assert not loss.fast_path_available  # another estimator
    batch = _batch(spec)
    plain = DQNLoss(copy.deepcopy(loss.value_network), action_space=spec, delay_value=True)
    plain.make_value_estimator(ValueEstimators.TD1, gamma=0.9)
    plain.load_state_dict(loss.state_dict())
    torch.testing.assert_close(
        loss(batch.clone())["loss"], plain(batch.clone())["loss"], rtol=0, atol=0
    )


def test_stored_keys_and_split_minibatches_feed_the_loss():
    spec = OneHot(2)
    _, fast = _pair(spec)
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
    from torchrl_coin.training._fast import LeafwiseTensorStorage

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
        assert (plain.storage._storage[:n] == fast.storage._storage[:n]).all()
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
    assert (plain.storage._storage == fast.storage._storage).all()
    # a state_dict round trip replaces the stored tensordict: writes still land in it
    fresh = ReplayBuffer(storage=LeafwiseTensorStorage(10))
    fresh.extend(data[:3])
    fresh.load_state_dict(fast.state_dict())
    fresh.extend(data[:1])
    fast.extend(data[:1])
    assert len(fresh) == len(fast) == 10
    assert (fresh.storage._storage == fast.storage._storage).all()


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
