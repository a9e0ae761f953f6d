"""Optimism on the task's scale (RewardScale, ScaledBonus, the scaled start offset) and the
converged trigger (Definition 5 for DQN: waits for learning, TD errors on the reward's
scale, the last iteration absorbed), alone and inside DualCOIN."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import (
    ConvergedTrigger,
    RewardScale,
    ScaledBonus,
    ScaledStart,
    ScheduleTrigger,
    make_trigger,
)
from torchrl_coin.experimental import AbsorbingRewardOffset
from torchrl_coin.training import DQNConfig

GAMMA = 0.9


def _batch(rewards, done, returns, n_obs=3):
    n = len(rewards)
    obs = torch.randn(n, n_obs)
    return TensorDict(
        {
            "observation": obs,
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,)), 2),
            "next": {
                "observation": torch.randn(n, n_obs),
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(n, 1),
                "done": torch.tensor(done).reshape(n, 1),
                "terminated": torch.tensor(done).reshape(n, 1),
                "episode_reward": torch.tensor(returns, dtype=torch.float32).reshape(n, 1),
            },
        },
        batch_size=[n],
    )


# ------------------------------------------------------------------ the scale
def test_value_scale_reward_bound_and_return_bound():
    s = RewardScale()
    s.observe(rewards=torch.tensor([0.0, 0.5]), returns=torch.tensor([0.5]))
    assert s.value_scale(0.99) == pytest.approx(50.0)  # V_max = max |r| / (1 - gamma)
    assert s.value_scale(0.99, "return") == pytest.approx(0.5)  # sparse: the return bounds it
    s.observe(rewards=torch.ones(4), returns=torch.tensor([400.0]))
    assert s.value_scale(0.99, "return") == pytest.approx(100.0)  # long dense: the discount
    with pytest.raises(ValueError, match="basis"):
        s.value_scale(0.99, "median")
    s.observe(rewards=torch.tensor([float("nan"), -3.0]), returns=torch.tensor([float("inf")]))
    assert s.max_abs_reward == 3.0 and s.max_abs_return == 400.0  # non-finite ignored


def test_scale_state_round_trip_and_bad_state():
    s = RewardScale()
    s.observe(rewards=torch.tensor([2.0]), returns=torch.tensor([-7.0]))
    t = RewardScale()
    t.load_state_dict(s.state_dict())
    assert (t.max_abs_reward, t.max_abs_return) == (2.0, 7.0)
    with pytest.raises(ValueError, match="max_abs_reward"):
        t.load_state_dict({"max_abs_reward": -1.0})


@pytest.mark.parametrize("c", [0.01, 1.0, 300.0])
def test_scaled_bonus_follows_the_reward_scale(c):
    """The same fraction means the same optimism on any reward scale: b scales with c and
    lowers every value (Lemma 2: by b / (1 - gamma)) by fraction * V_scale."""
    s = RewardScale()
    rule = ScaledBonus(GAMMA, s, fraction=0.25, basis="return")
    s.observe(rewards=c * torch.tensor([1.0, 0.0]), returns=c * torch.tensor([4.0]))
    b = rule(None)
    assert b == pytest.approx(0.25 * (1 - GAMMA) * 4.0 * c, rel=1e-5)
    assert b / (1 - GAMMA) == pytest.approx(0.25 * s.value_scale(GAMMA, "return"), rel=1e-5)
    # on the reward basis the bonus is a fraction of the largest reward
    assert ScaledBonus(GAMMA, s, fraction=0.25)(None) == pytest.approx(0.25 * c, rel=1e-5)


def test_scaled_bonus_skips_before_any_reward():
    assert ScaledBonus(GAMMA, RewardScale())(None) is None
    with pytest.raises(ValueError, match="RewardScale"):
        ScaledBonus(GAMMA, 1.0)


# ------------------------------------------------------------ the trigger alone
def _measure(t, updates, probe, td=0.01, r=1.0, v=10.0):
    t.observe_convergence(
        updates=updates, probe_value=probe, td_error=td, reward_scale=r, value_scale=v
    )
    return t.ready()


def test_converged_waits_for_updates_and_for_values_to_move():
    t = ConvergedTrigger(threshold=0.1, min_updates=100, min_value_change=0.1)
    assert not _measure(t, 0, 0.0)  # no learning: never, however small the TD errors
    assert not _measure(t, 50, 0.0)  # too few updates
    assert not _measure(t, 200, 0.5)  # values moved by 0.05 scales only
    assert _measure(t, 300, 2.0)  # moved by 0.2 scales, TD errors small


def test_converged_td_errors_are_measured_on_the_reward_scale():
    t = ConvergedTrigger(threshold=0.1, min_updates=0)
    _measure(t, 1, 0.0)
    assert not _measure(t, 2, 5.0, td=0.5, r=1.0)  # 0.5 of a reward: not converged
    assert _measure(t, 3, 5.0, td=0.5, r=10.0)  # 0.05 of a reward: converged


def test_converged_waits_until_the_last_bonus_is_absorbed():
    t = ConvergedTrigger(threshold=0.1, min_updates=10, absorbed=0.8)
    _measure(t, 1, 0.0)
    assert _measure(t, 20, 5.0)
    t.fired()
    t.observe_bonus(10.0)
    assert not _measure(t, 25, 0.0)  # too few updates since
    assert not _measure(t, 40, -2.0)  # fell by 7 of 10
    assert _measure(t, 60, -3.5)  # fell by 8.5 >= 0.8 * 10
    assert t.metrics()["absorbed"] == pytest.approx(0.85)


def test_converged_once_and_state_round_trip():
    t = make_trigger("converged-once", min_updates=0)
    _measure(t, 1, 0.0)
    assert _measure(t, 2, 5.0)
    t.fired()
    t.observe_bonus(0.0)
    u = ConvergedTrigger(min_updates=0, once=True)
    u.load_state_dict(t.state_dict())
    assert not _measure(u, 3, 5.0) and u.fired_count == 1


def test_converged_bad_arguments():
    for kwargs, match in [
        ({"threshold": -1}, "threshold"),
        ({"absorbed": 1.5}, "absorbed"),
        ({"min_updates": -1}, "min_updates"),
        ({"check_every": 0}, "check_every"),
    ]:
        with pytest.raises(ValueError, match=match):
            ConvergedTrigger(**kwargs)


# --------------------------------------------------------- inside DualCOIN
def _parts(gamma=GAMMA):
    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[16]), in_keys=["observation"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=gamma)
    off = AbsorbingRewardOffset(terminal="absorbing", gamma=GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(1000), batch_size=8, transform=off)
    return qnet, loss, off, rb


def test_dual_coin_converged_never_fires_before_learning():
    torch.manual_seed(0)
    _qnet, loss, _off, rb = _parts()
    coin = DualCOIN.from_loss(
        loss,
        rb,
        trigger=make_trigger("converged", **{"threshold": 1e9, "min_updates": 0, "check_every": 1}),
        bonus_rule=0.5,
        start=None,
    )
    for _ in range(50):  # stable returns, no gradient step: an untrained agent
        batch = _batch([1.0] * 4, [False, False, False, True], [9.0] * 4)
        coin.observe(batch)
        rb.extend(batch)
        assert coin.step() is None
    assert coin.iterations == 0
    coin.observe_loss(rb.sample())  # one update: the values still have not moved
    coin.step()
    assert coin.iterations == 0


def test_dual_coin_observe_loss_advances_the_absorbing_value():
    _qnet, loss, off, rb = _parts()
    coin = DualCOIN.from_loss(loss, rb, bonus_rule=0.5, trigger="one-shot", start=1.0)
    coin.observe_loss()
    assert coin.updates == 1
    assert float(off.absorbing_value) == pytest.approx(-1.0 * 0.005, rel=1e-4)


def test_dual_coin_scaled_start_offset_waits_for_learning():
    _qnet, loss, _off, rb = _parts()
    coin = DualCOIN.from_loss(
        loss,
        rb,
        bonus_rule="scaled",
        trigger="one-shot",
        start=ScaledStart(fraction=2.0, basis=None, floor=None, scale_basis="return"),
    )
    assert coin.offset == pytest.approx(0.1)  # eps_b until the scale is known
    zeros = _batch([0.0] * 4, [False, False, False, True], [0.0] * 4)
    coin.observe(zeros)
    rb.extend(zeros)
    coin.observe_loss()
    assert coin.step() is None and coin.offset == pytest.approx(0.1)  # no reward seen yet
    fresh = DualCOIN.from_loss(
        loss,
        rb,
        reward_offset=AbsorbingRewardOffset(terminal="absorbing", gamma=GAMMA),
        bonus_rule="scaled",
        trigger="one-shot",
        start=ScaledStart(fraction=2.0),
    )
    batch = _batch([0.0, 1.0, 0.0, 0.0], [False, False, False, True], [0.0, 0.0, 0.0, 1.0])
    fresh.observe(batch)
    fresh.step()
    assert fresh.offset == pytest.approx(0.1)  # a reward, but no learner update yet
    coin.observe(batch)
    rb.extend(batch)
    coin.step()
    # B0 / (1 - gamma) = 2 value scales; value scale min(1, 1 / (1 - 0.9)) = 1
    assert coin.offset == pytest.approx(2.0 * (1 - GAMMA) * 1.0, rel=1e-5)
    assert coin.iterations == 0  # the start offset is not a COIN iteration


def test_dual_coin_gamma_from_the_loss_and_mismatch_errors():
    qnet, loss, _off, rb = _parts(gamma=0.95)
    with pytest.raises(ValueError, match=r"0\.9.*0\.95|0\.95.*0\.9"):
        DualCOIN.from_loss(
            loss, rb, trigger="one-shot", bonus_rule="reference", start=None
        )  # the offset says 0.9, the loss 0.95
    with pytest.raises(ValueError, match="value estimator gamma"):
        DualCOIN(
            RewardOffset(terminal="plain"),
            qnet,
            rb,
            gamma=0.9,
            loss_module=loss,
            trigger="one-shot",
            bonus_rule="reference",
            start=None,
        )
    with pytest.raises(ValueError, match="leave gamma out"):
        DualCOIN.from_loss(
            loss,
            rb,
            reward_offset=RewardOffset(terminal="plain"),
            gamma=0.9,
            trigger="one-shot",
            bonus_rule="reference",
            start=None,
        )


def test_dual_coin_trigger_options_beside_an_object_raise():
    with pytest.raises(ValueError, match="options are its own"):
        DualCOIN(
            RewardOffset(terminal="plain"),
            None,
            None,
            gamma=GAMMA,
            bonus_rule=0.5,
            trigger=ScheduleTrigger(3),
            window=5,
            initial_fraction=None,
        )
    with pytest.raises(ValueError, match=r"DispersionTrigger\(window="):
        DualCOIN(
            RewardOffset(terminal="plain"),
            *_parts()[:1],
            _parts()[3],
            gamma=GAMMA,
            bonus_rule=0.5,
            trigger="converged",
            window=5,
            initial_fraction=None,
        )


def test_dual_coin_horizon_only_for_the_rules_that_read_it():
    DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=GAMMA,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )  # no horizon needed
    with pytest.raises(ValueError, match="horizon"):
        _qnet, loss, _off, rb = _parts()
        DualCOIN.from_loss(loss, rb, bonus_rule="paper", trigger="one-shot", start=None)


def test_dual_coin_state_round_trip_with_the_new_state():
    _qnet, loss, off, rb = _parts()
    coin = DualCOIN.from_loss(
        loss,
        rb,
        trigger=make_trigger("converged", **{"min_updates": 0, "check_every": 1}),
        bonus_rule="scaled",
        start=ScaledStart(fraction=1.0),
    )
    batch = _batch([1.0] * 4, [False, False, False, True], [4.0] * 4)
    coin.observe(batch)
    rb.extend(batch)
    for _ in range(3):
        coin.observe_loss()
        coin.step()
    sd = coin.state_dict()
    _qnet2, loss2, off2, rb2 = _parts()
    rb2.load_state_dict(rb.state_dict())  # the buffer holds the transform's state
    other = DualCOIN.from_loss(
        loss2,
        rb2,
        trigger=make_trigger("converged", **{"min_updates": 0, "check_every": 1}),
        bonus_rule="scaled",
        start=ScaledStart(fraction=1.0),
    )
    other.load_state_dict(sd)
    assert other.offset == coin.offset and other.updates == 3
    assert float(off2.absorbing_value) == float(off.absorbing_value)
    assert other.scale.state_dict() == coin.scale.state_dict()
    assert all(math.isfinite(v) for v in other.metrics().values())


def test_nonterminal_start_makes_every_nonterminal_shifted_reward_at_most_zero():
    """Dense rewards (CartPole-like): B0 is the largest non-terminal reward; a sparse goal
    paid only on termination (MiniGrid-like) leaves the initial offset: its optimism is the
    terminal value's business."""
    _qnet, loss, _off, rb = _parts()
    dense = DualCOIN.from_loss(
        loss,
        rb,
        bonus_rule="scaled",
        trigger="one-shot",
        start=ScaledStart(fraction=1.0, basis="nonterminal"),
    )
    batch = _batch([1.0, 1.0, 1.0, 1.0], [False, False, False, True], [4.0] * 4)
    dense.observe(batch)
    rb.extend(batch)
    dense.observe_loss()
    dense.step()
    assert dense.offset == pytest.approx(1.0)
    sparse = DualCOIN.from_loss(
        loss,
        rb,
        reward_offset=AbsorbingRewardOffset(terminal="absorbing", gamma=GAMMA),
        bonus_rule="scaled",
        trigger="one-shot",
        start=ScaledStart(fraction=1.0, basis="nonterminal", floor=None),
    )
    goal = _batch([0.0, 0.0, 0.0, 0.9], [False, False, False, True], [0.0, 0.0, 0.0, 0.9])
    sparse.observe(goal)
    sparse.observe_loss()
    sparse.step()
    assert sparse.offset == pytest.approx(0.1) and sparse.initialised  # eps_b stays
    assert sparse.scale.max_nonterminal_reward == 0.0
    assert sparse.scale.max_abs_reward == pytest.approx(0.9)
    with pytest.raises(ValueError, match="basis"):
        DualCOIN.from_loss(
            loss,
            rb,
            reward_offset=RewardOffset(terminal="plain"),
            trigger="one-shot",
            bonus_rule="reference",
            start=ScaledStart(basis="terminal"),
        )


def _started(rewards, terminated, returns, floor=None):
    """A controller with the bound start on a closed-form offset, after one batch, one
    learner update and one step (where the scaled start is set)."""
    _qnet, loss, _off, rb = _parts()
    coin = DualCOIN.from_loss(
        loss,
        rb,
        reward_offset=RewardOffset(terminal="closed-form", gamma=GAMMA),
        bonus_rule="scaled",
        trigger="one-shot",
        start=ScaledStart(fraction=1.0, basis="bound", floor=floor),
    )
    batch = _batch(rewards, terminated, returns)
    coin.observe(batch)
    rb.extend(batch)
    coin.observe_loss()
    coin.step()
    return coin


def test_optimism_bound_tells_per_step_rewards_from_terminal_ones():
    """``max(0, r_nt) / (1 - gamma) + max(0, r_T)`` bounds every discounted return: a
    reward paid on every step counts 1 / (1 - gamma) times, a terminal one once."""
    scale = RewardScale()
    scale.observe(
        rewards=torch.tensor([0.0, -1.0, 0.5, 0.8]),
        terminated=torch.tensor([False, False, False, True]),
    )
    assert scale.max_nonterminal_reward == pytest.approx(0.5)
    assert scale.max_terminal_reward == pytest.approx(0.8)
    assert scale.optimism_bound(0.9) == pytest.approx(0.5 / 0.1 + 0.8)
    # step penalties only: no return above 0, so the bound is 0
    penalties = RewardScale()
    penalties.observe(rewards=-torch.ones(3), terminated=torch.tensor([False, False, True]))
    assert penalties.optimism_bound(0.99) == 0.0
    # the bound really bounds: the best return of a chain paying r_nt then r_T
    gamma = 0.9
    best = sum(0.5 * gamma**t for t in range(200)) + 0.8 * gamma**200
    assert best <= scale.optimism_bound(gamma) + 1e-9
    restored = RewardScale()
    restored.load_state_dict(scale.state_dict())
    assert restored.max_terminal_reward == pytest.approx(0.8)


def test_bound_start_puts_every_true_value_at_or_below_zero():
    """``start_basis="bound"``: B0 = (1 - gamma) * bound. Dense (+1 per step, CartPole-
    like): 1 + (1 - gamma) * 1; sparse goal of 0.9 paid on termination: (1 - gamma) *
    0.9, where the reward basis would give 0.9; step penalties only: 0. Before any
    non-zero reward the initial offset (eps_b) stays."""
    _qnet, loss, _off, rb = _parts()
    dense = _started([1.0] * 4, [False, False, False, True], [4.0] * 4)
    assert dense.offset == pytest.approx(1.0 + (1 - GAMMA) * 1.0)
    # the closed-form shifted value of "+1 forever" is then at or below 0
    assert (1.0 - dense.offset) / (1 - GAMMA) <= 0.0
    sparse = _started([0.0, 0.0, 0.0, 0.9], [False, False, False, True], [0.0, 0.0, 0.0, 0.9])
    assert sparse.offset == pytest.approx((1 - GAMMA) * 0.9) and sparse.initialised
    # the goal's terminal shifted value r - B / (1 - gamma) is then exactly 0
    assert 0.9 - sparse.offset / (1 - GAMMA) == pytest.approx(0.0, abs=1e-6)
    penalties = _started([-1.0] * 4, [False, False, False, True], [-4.0] * 4)
    assert penalties.offset == 0.0 and penalties.initialised
    nothing = _started([0.0] * 4, [False, False, False, False], [0.0] * 4)
    assert nothing.offset == pytest.approx(0.1) and not nothing.initialised
    with pytest.raises(ValueError, match="basis"):
        DualCOIN.from_loss(
            loss,
            rb,
            reward_offset=RewardOffset(terminal="plain"),
            trigger="one-shot",
            bonus_rule="reference",
            start=ScaledStart(basis="bounds"),
        )
    with pytest.raises(ValueError, match="start_basis"):
        DQNConfig(start_basis="bounds").validate()


def test_start_floor_keeps_the_scaled_start_at_or_above_it():
    """A tight bound on a sparse goal gives B0 = (1 - gamma) * 0.9; ``start_floor`` keeps
    it at the floor; a dense task's larger bound is untouched."""
    _qnet, loss, _off, rb = _parts()
    goal = ([0.0, 0.0, 0.0, 0.9], [False, False, False, True], [0.0, 0.0, 0.0, 0.9])
    assert _started(*goal, floor=0.5).offset == pytest.approx(0.5)
    assert _started(*goal).offset == pytest.approx((1 - GAMMA) * 0.9)
    dense = ([1.0] * 4, [False, False, False, True], [4.0] * 4)
    assert _started(*dense, floor=0.5).offset == pytest.approx(1.0 + (1 - GAMMA))
    with pytest.raises(ValueError, match="floor"):
        DualCOIN.from_loss(
            loss,
            rb,
            reward_offset=RewardOffset(terminal="plain"),
            trigger="one-shot",
            bonus_rule="reference",
            start=ScaledStart(floor=-1.0),
        )
