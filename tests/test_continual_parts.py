"""The parts of continual optimism under function approximation: the Definition-5 trigger on
fresh transitions, the optimism gap, the snapshot anchor and DualCOIN's iteration hooks."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import GreedyTDTrigger, OptimismGap, make_bonus_rule
from torchrl_coin.coin.optimism import optimism_gap
from torchrl_coin.objectives import SnapshotAnchorDQNLoss

# ------------------------------------------------------------------ GreedyTDTrigger


def _measure(t, updates, td, scale=1.0):
    t.observe_convergence(updates=updates, td_error=td, reward_scale=scale, probe_value=0.0)
    return t.ready()


def test_greedy_td_fires_only_after_patience_settled_checks():
    t = GreedyTDTrigger(threshold=0.1, patience=3, min_updates=0)
    assert [_measure(t, 10 * i, 0.05) for i in range(1, 4)] == [False, False, True]


def test_greedy_td_an_unsettled_check_resets_the_streak():
    t = GreedyTDTrigger(threshold=0.1, patience=2, min_updates=0)
    assert not _measure(t, 10, 0.05)
    assert not _measure(t, 20, 0.5)  # unsettled: the streak starts again
    assert not _measure(t, 30, 0.05)
    assert _measure(t, 40, 0.05)


def test_greedy_td_compares_with_the_reward_scale():
    t = GreedyTDTrigger(threshold=0.1, patience=1, min_updates=0)
    assert not _measure(t, 10, 0.5, scale=1.0)  # 0.5 of max |r|
    assert _measure(t, 20, 0.5, scale=10.0)  # 0.05 of max |r|
    assert t.td_ratio == pytest.approx(0.05)


def test_greedy_td_does_not_fire_before_any_reward_nor_on_nan():
    t = GreedyTDTrigger(threshold=0.1, patience=1, min_updates=0)
    assert not _measure(t, 10, 0.0, scale=0.0)  # no reward seen: no scale
    assert not _measure(t, 20, math.nan)
    assert not _measure(t, 30, None)


def test_greedy_td_spaces_iterations_by_min_updates_only():
    t = GreedyTDTrigger(threshold=0.1, patience=1, min_updates=100)
    assert not _measure(t, 50, 0.0)
    assert _measure(t, 100, 0.0)
    t.fired()
    assert not _measure(t, 150, 0.0)
    assert _measure(t, 200, 0.0)
    assert t.fired_count == 1


def test_greedy_td_ready_needs_a_fresh_measurement():
    t = GreedyTDTrigger(threshold=0.1, patience=1, min_updates=0)
    assert _measure(t, 10, 0.0)
    assert not t.ready()  # the same measurement does not fire twice


def test_greedy_td_state_round_trip():
    t = GreedyTDTrigger(threshold=0.1, patience=3, min_updates=0)
    _measure(t, 10, 0.01)
    _measure(t, 20, 0.01)
    u = GreedyTDTrigger(threshold=0.1, patience=3, min_updates=0)
    u.load_state_dict(t.state_dict())
    assert _measure(u, 30, 0.01) and _measure(t, 30, 0.01)


@pytest.mark.parametrize(
    "kwargs", [{"threshold": -1}, {"patience": 0}, {"min_updates": -1}, {"check_every": 0}]
)
def test_greedy_td_bad_options(kwargs):
    with pytest.raises(ValueError, match="GreedyTDTrigger"):
        GreedyTDTrigger(**kwargs)


# ------------------------------------------------------------------ OptimismGap


def test_optimism_gap_per_state():
    q = torch.tensor([[0.0, 2.0, 1.0], [3.0, -1.0, -2.0]])
    assert optimism_gap(q, torch.tensor([1, 0])).tolist() == [-1.0, -4.0]
    assert optimism_gap(q, torch.tensor([2, 1])).tolist() == [1.0, 4.0]


def test_optimism_gap_after_every_value_fell_alike_stays_negative():
    """Shared features lowering every action by the same drop leave nothing optimistic."""
    q = torch.tensor([[10.0, 4.0], [8.0, 2.0]])
    gap = OptimismGap()
    gap.mark(q, unit=50.0)
    m = gap.measure(q - 50.0)
    assert m["greedy_changed"] == 0.0
    assert m["optimism_gap"] == pytest.approx(-6.0 / 50.0)
    # where only the greedy actions fell (a Q-table), every state turns optimistic
    m = gap.measure(q - torch.tensor([[50.0, 0.0], [50.0, 0.0]]))
    assert m["greedy_changed"] == 1.0
    assert m["optimism_gap"] == pytest.approx((50.0 - 6.0) / 50.0)


def test_optimism_gap_bad_input():
    gap = OptimismGap()
    assert gap.measure(torch.zeros(2, 2)) == {}  # nothing marked yet
    with pytest.raises(ValueError, match="unit"):
        gap.mark(torch.zeros(2, 2), unit=0.0)
    gap.mark(torch.zeros(2, 2), unit=1.0)
    with pytest.raises(ValueError, match="probe states"):
        gap.measure(torch.zeros(3, 2))


# ------------------------------------------------------------------ SnapshotAnchorDQNLoss


def _actor(seed=0):
    torch.manual_seed(seed)
    return QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2)
    )


def _batch(n=16):
    spec = OneHot(2)
    return TensorDict(
        {
            "observation": torch.randn(n, 3),
            "action": spec.rand((n,)),
            "next": {
                "observation": torch.randn(n, 3),
                "reward": torch.ones(n, 1),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        batch_size=[n],
    )


def _train(loss, steps=20):
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    batch = _batch()
    for _ in range(steps):
        out = loss(batch.clone())
        opt.zero_grad()
        out["loss"].backward()
        opt.step()


def test_snapshot_is_frozen_without_release_and_anchors_untaken_actions():
    loss = SnapshotAnchorDQNLoss(_actor(), action_space="one-hot")
    loss.make_value_estimator(gamma=0.9)
    loss.take_snapshot()
    snap = loss.snapshot_params.data.clone()
    _train(loss)
    assert (loss.snapshot_params.data == snap).all()
    assert not (loss.value_network_params.data == snap).all()
    # the anchor term is the distance of the untaken actions to the snapshot's values
    batch = _batch(4)
    with torch.no_grad():
        with loss.snapshot_params.to_module(loss.value_network):
            q_snap = loss.value_network(batch.clone())["action_value"]
        with loss.value_network_params.to_module(loss.value_network):
            q = loss.value_network(batch.clone())["action_value"]
        untaken = 1.0 - batch["action"].float()
        expected = (((q - q_snap) ** 2) * untaken).sum(-1).mean()
        assert float(loss.other_actions_loss(batch)) == pytest.approx(float(expected), rel=1e-5)


def test_snapshot_release_moves_it_in_training_steps_only():
    loss = SnapshotAnchorDQNLoss(_actor(), action_space="one-hot", release=0.5)
    loss.make_value_estimator(gamma=0.9)
    loss.take_snapshot()
    _train(loss, steps=5)
    snap = loss.snapshot_params.data.clone()
    with torch.no_grad():  # a measurement (e.g. DualCOIN's TD errors) leaves it as it is
        loss(_batch())
    assert (loss.snapshot_params.data == snap).all()
    loss(_batch())
    assert not (loss.snapshot_params.data == snap).all()


def test_snapshot_before_the_first_snapshot_anchors_at_the_target_network():
    loss = SnapshotAnchorDQNLoss(_actor(), action_space="one-hot")
    loss.make_value_estimator(gamma=0.9)
    with torch.no_grad():
        loss.target_value_network_params.data.apply_(lambda x: x.add_(0.3))
    batch = _batch(4)
    from torchrl_coin.objectives import AllActionDQNLoss

    ref = AllActionDQNLoss(_actor(), action_space="one-hot")
    ref.load_state_dict(
        {k: v for k, v in loss.state_dict().items() if not k.startswith("snapshot")}, strict=False
    )
    with torch.no_grad():
        assert float(loss.other_actions_loss(batch)) == pytest.approx(
            float(ref.other_actions_loss(batch)), rel=1e-6
        )


def test_snapshot_state_round_trip():
    loss = SnapshotAnchorDQNLoss(_actor(), action_space="one-hot")
    loss.make_value_estimator(gamma=0.9)
    loss.take_snapshot()
    _train(loss, steps=3)
    other = SnapshotAnchorDQNLoss(_actor(1), action_space="one-hot")
    other.make_value_estimator(gamma=0.9)
    assert not other.has_snapshot
    other.load_state_dict(loss.state_dict())
    assert other.has_snapshot
    assert (other.snapshot_params.data == loss.snapshot_params.data).all()


def test_snapshot_bad_input():
    with pytest.raises(ValueError, match="release"):
        SnapshotAnchorDQNLoss(_actor(), action_space="one-hot", release=1.5)
    lazy = QValueActor(MLP(out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2))
    with pytest.raises(ValueError, match="lazy"):
        SnapshotAnchorDQNLoss(lazy, action_space="one-hot")


# ------------------------------------------------------------------ DualCOIN integration


def _loop(coin, rb, loss, env, steps, qnet, opt):
    td = env.reset()
    keep = [
        "observation",
        "action",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "done"),
        ("next", "terminated"),
        ("next", "truncated"),
        ("next", "episode_reward"),
    ]
    for step in range(steps):
        with torch.no_grad():
            td = qnet(td)
        td, nxt = env.step_and_maybe_reset(td)
        tr = td.select(*keep, strict=False).unsqueeze(0)
        rb.extend(tr)
        coin.observe(tr)
        if step >= 50:
            sample = rb.sample()
            out = loss(sample)
            opt.zero_grad()
            out["loss"].backward()
            opt.step()
            coin.observe_loss(sample)
        coin.step()
        td = nxt


def test_dual_coin_with_greedy_td_iterates_marks_optimism_and_calls_hooks():
    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

    from torchrl_coin.envs import BridgeEnv

    torch.manual_seed(0)
    env = TransformedEnv(BridgeEnv(7, seed=0), Compose(StepCounter(25), RewardSum()))
    qnet = QValueActor(
        MLP(in_features=env.base_env.num_cells, out_features=4, num_cells=[16]),
        in_keys=["observation"],
        spec=env.action_spec,
    )
    offset = RewardOffset(terminal="closed-form", gamma=0.9)
    rb = ReplayBuffer(storage=LazyTensorStorage(2000), batch_size=16, transform=offset)
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=0.9)
    trigger = GreedyTDTrigger(threshold=1e9, patience=1, min_updates=0, check_every=100)
    coin = DualCOIN.from_loss(loss, rb, trigger=trigger, bonus_rule=0.2, start=None)
    bonuses = []
    coin.register_iteration_hook(bonuses.append)
    _loop(coin, rb, loss, env, 450, qnet, torch.optim.Adam(loss.parameters(), lr=1e-3))
    # measured every 100 env steps (the trigger's check_every, found by its type)
    assert coin.iterations >= 2
    assert bonuses == [pytest.approx(0.2)] * coin.iterations
    m = coin.metrics()
    assert {"coin/optimism_gap", "coin/greedy_changed", "coin/td_error_ratio"} <= set(m)
    assert 0.0 <= m["coin/greedy_changed"] <= 1.0
    # the reference and unit survive a checkpoint
    state = coin.state_dict()
    assert state["meter"]["optimism"]["unit"] == pytest.approx(0.2 / (1 - 0.9))
    with pytest.raises(ValueError, match="callable"):
        coin.register_iteration_hook(3)


def test_snapshot_free_greedy_does_not_hold_the_action_greedy_now():
    loss = SnapshotAnchorDQNLoss(_actor(), action_space="one-hot", free_greedy=True)
    loss.make_value_estimator(gamma=0.9)
    loss.take_snapshot()
    _train(loss, steps=10)
    batch = _batch(8)
    with torch.no_grad():
        with loss.snapshot_params.to_module(loss.value_network):
            q_snap = loss.value_network(batch.clone())["action_value"]
        with loss.value_network_params.to_module(loss.value_network):
            q = loss.value_network(batch.clone())["action_value"]
        greedy = torch.nn.functional.one_hot(q.argmax(-1), 2).float()
        held = (1.0 - batch["action"].float()) * (1.0 - greedy)
        expected = (((q - q_snap) ** 2) * held).sum(-1).mean()
        assert float(loss.other_actions_loss(batch)) == pytest.approx(float(expected), rel=1e-5)
    with pytest.raises(ValueError, match="free_greedy"):
        SnapshotAnchorDQNLoss(_actor(), action_space="one-hot", free_greedy=1)


def test_shift_at_iteration_snapshots_then_moves_online_and_target_values():
    loss = SnapshotAnchorDQNLoss(_actor(), action_space="one-hot")
    loss.make_value_estimator(gamma=0.9)
    batch = _batch(5)

    def q(params):
        with torch.no_grad(), params.to_module(loss.value_network):
            return loss.value_network(batch.clone())["action_value"]

    online, target = q(loss.value_network_params), q(loss.target_value_network_params)
    loss.shift_at_iteration(0.3)  # -0.3 / (1 - 0.9) = -3 on every value
    assert loss.has_snapshot
    assert torch.allclose(q(loss.snapshot_params), online)  # taken before the shift
    assert torch.allclose(q(loss.value_network_params), online - 3.0, atol=1e-5)
    assert torch.allclose(q(loss.target_value_network_params), target - 3.0, atol=1e-5)


def test_shift_values_needs_an_output_bias():
    from torchrl_coin.objectives import shift_values

    net = QValueActor(torch.nn.Linear(3, 2, bias=False), in_keys=["observation"], spec=OneHot(2))
    loss = DQNLoss(net, action_space="one-hot", delay_value=True)
    with pytest.raises(ValueError, match=r"output nn\.Linear with a bias"):
        shift_values(loss, -1.0)


def test_greedy_td_does_not_fire_on_an_untrained_agent():
    """An untrained greedy agent repeats itself: here it walks to the +30 goal in every
    episode (returns with no dispersion at all), but the Bellman residual of its untrained
    network along those transitions is not small on the reward's scale."""
    from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv

    from torchrl_coin.envs import BridgeEnv

    torch.manual_seed(1)
    env = TransformedEnv(BridgeEnv(7, seed=0), Compose(StepCounter(25), RewardSum()))
    qnet = QValueActor(
        MLP(in_features=env.base_env.num_cells, out_features=4, num_cells=[16]),
        in_keys=["observation"],
        spec=env.action_spec,
    )
    rb = ReplayBuffer(storage=LazyTensorStorage(2000), batch_size=16, transform=RewardOffset())
    loss = DQNLoss(qnet, action_space=env.action_spec, delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    trigger = GreedyTDTrigger(threshold=0.05, patience=3, min_updates=0, check_every=100)
    rule = make_bonus_rule("paper", gamma=0.99, horizon=25)
    coin = DualCOIN.from_loss(loss, rb, trigger=trigger, bonus_rule=rule, start=None)
    td = env.reset()
    returns = []
    for _ in range(1500):  # updates are counted, the network is never trained
        with torch.no_grad():
            td = qnet(td)
        td, nxt = env.step_and_maybe_reset(td)
        tr = td.select("observation", "action", "next", strict=False).unsqueeze(0)
        rb.extend(tr)
        coin.observe(tr)
        coin.observe_loss(rb.sample())
        if bool(td["next", "done"]):
            returns.append(float(td["next", "episode_reward"]))
        coin.step()
        td = nxt
    assert len(returns) > 300 and set(returns) == {30.0}
    assert coin.iterations == 0
    assert trigger.td_ratio > trigger.threshold and trigger.streak == 0
