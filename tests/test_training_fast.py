"""The fast paths of the DQN loop give what the plain TorchRL path gives."""

from __future__ import annotations

import copy
import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import RewardOffset
from torchrl_coin.training._fast import FastDQNLoss
from torchrl_coin.training.dqn import (
    DQNConfig,
    PolyakUpdate,
    _minibatches,
    _stored_keys,
    train_dqn,
)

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


def _pair(spec, gamma=0.97):
    actor = _actor(spec)
    plain = DQNLoss(copy.deepcopy(actor), action_space=spec, delay_value=True)
    fast = FastDQNLoss(copy.deepcopy(actor), action_space=spec, delay_value=True)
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


@pytest.mark.parametrize("spec", [OneHot(3), Categorical(3)], ids=["one-hot", "categorical"])
def test_fast_loss_matches_dqn_loss(spec):
    plain, fast = _pair(spec)
    assert fast.fast_path_available
    batch_p, batch_f = _batch(spec), _batch(spec)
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
    loss = FastDQNLoss(_actor(spec), action_space=spec, delay_value=True, double_dqn=True)
    loss.make_value_estimator(gamma=0.9)
    assert not loss.fast_path_available
    plain, fast = _pair(spec)
    batch = _batch(spec)
    batch.set("priority_weight", torch.linspace(0.1, 1.0, 32))
    torch.testing.assert_close(
        fast(batch.clone())["loss"], plain(batch.clone())["loss"], rtol=0, atol=0
    )


def test_stored_keys_and_split_minibatches_feed_the_loss():
    spec = OneHot(2)
    _, fast = _pair(spec)
    offset = RewardOffset(0.5, terminal_correction=True, gamma=0.97)
    keys = _stored_keys(fast, offset)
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
    parts = list(_minibatches(rb, 3, 8, fast=True))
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
    assert list(_minibatches(rb, 0, 8, fast=True)) == []


@pytest.mark.parametrize("strategy", ["dual-coin", "egreedy"])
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
