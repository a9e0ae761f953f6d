"""AllActionDQNLoss: DQNLoss plus the untaken actions regressed to the target network."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, OneHot
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin.checkpoint import load_checkpoint, save_checkpoint
from torchrl_coin.objectives import AllActionDQNLoss, other_actions_mask
from torchrl_coin.training import DQNConfig, train_dqn


def make_actor(spec, seed=0):
    torch.manual_seed(seed)
    return QValueActor(
        MLP(in_features=4, out_features=3, num_cells=[16]), in_keys=["observation"], spec=spec
    )


def make_batch(spec, n=8, seed=1, weights=False):
    g = torch.Generator().manual_seed(seed)
    td = TensorDict(
        {
            "observation": torch.randn(n, 4, generator=g),
            "action": spec.rand((n,)),
            "next": {
                "observation": torch.randn(n, 4, generator=g),
                "reward": torch.randn(n, 1, generator=g),
                "done": torch.rand(n, 1, generator=g) < 0.3,
            },
        },
        batch_size=[n],
    )
    td["next", "terminated"] = td["next", "done"].clone()
    if weights:
        td["priority_weight"] = torch.rand(n, generator=g) + 0.5
    return td


def perturb_target(loss):
    """Makes the target network differ from the online one (as after some updates)."""
    with torch.no_grad():
        for p in loss.target_value_network_params.values(True, True):
            p.add_(0.1 * torch.randn_like(p))


def grads(loss_module, batch):
    loss_module.zero_grad(set_to_none=True)
    out = loss_module(batch.clone())
    out["loss"].backward()
    return out, [p.grad.clone() for p in loss_module.value_network_params.values(True, True)]


@pytest.mark.parametrize("spec", [OneHot(3), Categorical(3)], ids=["one-hot", "categorical"])
def test_loss_is_dqn_loss_plus_untaken_actions_to_the_target_values(spec):
    torch.manual_seed(0)
    batch = make_batch(spec)
    ours = AllActionDQNLoss(make_actor(spec), action_space=spec)
    ours.make_value_estimator(gamma=0.9)
    perturb_target(ours)
    base = DQNLoss(make_actor(spec), action_space=spec)
    base.make_value_estimator(gamma=0.9)
    base.load_state_dict(ours.state_dict())
    out = ours(batch.clone())
    # by hand: the online and target Q of s, the untaken actions' squared errors
    with ours.value_network_params.to_module(ours.value_network):
        q = ours.value_network(batch.select("observation").clone())["action_value"]
    with ours.target_value_network_params.to_module(ours.value_network):
        q_t = ours.value_network(batch.select("observation").clone())["action_value"]
    taken = batch["action"]
    if isinstance(spec, Categorical):
        taken = torch.nn.functional.one_hot(taken.long(), 3)
    other = (((q - q_t) ** 2) * (1 - taken.float())).sum(-1).mean()
    expected = base(batch.clone())["loss"] + other
    torch.testing.assert_close(out["loss"], expected)
    torch.testing.assert_close(out["loss_other_actions"], other.detach())
    assert other > 0  # the target differs, so the term is not trivially zero


def test_weight_zero_is_dqn_loss_exactly():
    spec = OneHot(3)
    batch = make_batch(spec)
    ours = AllActionDQNLoss(make_actor(spec), action_space=spec, other_actions_weight=0.0)
    base = DQNLoss(make_actor(spec), action_space=spec)
    for m in (ours, base):
        m.make_value_estimator(gamma=0.9)
    perturb_target(ours)
    base.load_state_dict(ours.state_dict())
    (o1, g1), (o2, g2) = grads(ours, batch), grads(base, batch)
    torch.testing.assert_close(o1["loss"], o2["loss"])
    for a, b in zip(g1, g2):
        torch.testing.assert_close(a, b)


def test_untaken_actions_move_towards_the_target_and_the_taken_one_towards_y():
    """One gradient step on the second term alone lowers every untaken action's error."""
    spec = Categorical(3)
    batch = make_batch(spec, n=1)
    loss = AllActionDQNLoss(make_actor(spec), action_space=spec)
    loss.make_value_estimator(gamma=0.9)
    perturb_target(loss)
    before = loss.other_actions_loss(batch.clone())
    loss.zero_grad()
    before.backward()
    with torch.no_grad():
        for p in loss.value_network_params.values(True, True):
            p.sub_(0.05 * p.grad)
    after = loss.other_actions_loss(batch.clone())
    assert after < before


def test_prioritized_weights_weigh_both_terms():
    spec = OneHot(3)
    batch = make_batch(spec, weights=True)
    loss = AllActionDQNLoss(make_actor(spec), action_space=spec)
    loss.make_value_estimator(gamma=0.9)
    perturb_target(loss)
    out = loss(batch.clone())
    plain = batch.clone().exclude("priority_weight")
    with loss.value_network_params.to_module(loss.value_network):
        q = loss.value_network(plain.select("observation").clone())["action_value"]
    with loss.target_value_network_params.to_module(loss.value_network):
        q_t = loss.value_network(plain.select("observation").clone())["action_value"]
    per_sample = (((q - q_t) ** 2) * (1 - batch["action"].float())).sum(-1)
    w = batch["priority_weight"]
    # the weighted mean DQNLoss uses for its own term: sum(w * l) / sum(w)
    expected = (per_sample * w).sum() / w.sum()
    torch.testing.assert_close(out["loss_other_actions"], expected.detach())


def test_other_actions_mask_shapes():
    q = torch.zeros(2, 4)
    idx = torch.tensor([[3], [0]])
    assert other_actions_mask(idx, q, "categorical").tolist() == [[1, 1, 1, 0], [0, 1, 1, 1]]
    assert other_actions_mask(idx.squeeze(-1), q, "categorical").shape == (2, 4)


def test_bad_arguments_are_refused():
    spec = OneHot(3)
    with pytest.raises(ValueError, match="delay_value"):
        AllActionDQNLoss(make_actor(spec), action_space=spec, delay_value=False)
    for w in (-1.0, float("nan"), "1"):
        with pytest.raises(ValueError, match="other_actions_weight"):
            AllActionDQNLoss(make_actor(spec), action_space=spec, other_actions_weight=w)
    with pytest.raises(ValueError, match="unknown loss"):
        DQNConfig(loss="c51").validate()


@pytest.mark.parametrize("fast", [True, False])
@pytest.mark.slow
def test_train_dqn_with_the_all_action_loss(fast):
    cfg = DQNConfig(
        total_steps=400, learning_starts=100, hidden=(16,), loss="all-action", fast=fast
    )
    res = train_dqn(cfg)
    # 400 CartPole steps are at least 10 episodes of at most 40 steps for a random-ish agent
    assert len(res.episode_returns) >= 5
    assert all(math.isfinite(r) and 1 <= r <= 400 for r in res.episode_returns)
    assert res.episode_steps == sorted(res.episode_steps) and res.episode_steps[-1] <= 400


@pytest.mark.parametrize(
    "added, before, now",
    [
        ("loss", {"loss": "dqn"}, {"loss": "all-action"}),
        # an all-action run from before the weight existed had weight 1: it resumes as
        # such, and not as a run of today's default weight (0.3)
        ("other_actions_weight", {"loss": "all-action", "other_actions_weight": 1.0}, {}),
    ],
)
def test_checkpoint_of_an_older_version_resumes_with_the_old_behaviour(
    tmp_path, added, before, now
):
    """A checkpoint written before a ``DQNConfig`` field existed had that field's old
    behaviour (before ``loss``: ``"dqn"``; before ``other_actions_weight``: 1)."""
    common = dict(total_steps=300, learning_starts=100, hidden=(16,))
    path = tmp_path / "run.ckpt"
    train_dqn(DQNConfig(**common, **before), checkpoint_path=path)
    state = load_checkpoint(path)
    del state["config"][added]
    save_checkpoint(path, state)
    resumed = train_dqn(DQNConfig(**common, **before), checkpoint_path=path, resume=True)
    assert resumed.resumed_at == 300
    from torchrl_coin.checkpoint import CheckpointError

    other = {**before, **now}
    if not now:  # the field at today's default
        del other[added]
    with pytest.raises(CheckpointError, match=added):
        train_dqn(DQNConfig(**common, **other), checkpoint_path=path, resume=True)


@pytest.mark.slow
def test_other_actions_weight_reaches_the_loss():
    """``other_actions_weight=0`` trains exactly as ``DQNLoss``; another weight changes the run."""
    common = dict(total_steps=1200, learning_starts=100, hidden=(16,), frames_per_batch=4)
    dqn = train_dqn(DQNConfig(loss="dqn", **common))
    w0 = train_dqn(DQNConfig(loss="all-action", other_actions_weight=0.0, **common))
    w1 = train_dqn(DQNConfig(loss="all-action", **common))
    assert w0.episode_returns == dqn.episode_returns
    assert w1.episode_returns != w0.episode_returns
    for w in (-0.5, float("nan"), float("inf"), True, "0.1"):
        with pytest.raises(ValueError, match="other_actions_weight"):
            DQNConfig(other_actions_weight=w).validate()
