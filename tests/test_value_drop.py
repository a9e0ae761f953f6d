"""The value drop an iteration asks of the converged trigger (Lemma 2 for the closed form,
``b`` per step left for terminal values that do not follow ``B``), and the trigger's
``value_drop="horizon"`` and ``accept_fitted`` options, alone and inside DualCOIN."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import ConvergedTrigger, make_trigger
from torchrl_coin.coin.value_drop import iteration_value_drop, terminal_charge

GAMMA = 0.9


def _brute_drop(bonus, gamma, length, charge_rise):
    """Mean over k = 1..L of the exact drop of a value k steps before the ending."""
    drops = [
        bonus * (1 - gamma**k) / (1 - gamma) + gamma**k * charge_rise for k in range(1, length + 1)
    ]
    return sum(drops) / length


@pytest.mark.parametrize("length", [1, 3, 17, 200])
def test_closed_form_drop_is_b_over_one_minus_gamma_for_every_length(length):
    # Lemma 2: a charge that follows B lowers every value by b / (1 - gamma)
    off = RewardOffset(terminal="closed-form", gamma=GAMMA)
    before, bonus = 0.4, 0.25
    rise = terminal_charge(off, before + bonus) - terminal_charge(off, before)
    assert rise == pytest.approx(bonus / (1 - GAMMA))
    assert iteration_value_drop(bonus, GAMMA, length, 0.0, rise) == pytest.approx(
        bonus / (1 - GAMMA)
    )


@pytest.mark.parametrize("length", [1, 4, 30])
def test_plain_drop_is_the_mean_of_b_per_discounted_step_left(length):
    off = RewardOffset(terminal="plain")
    assert terminal_charge(off, 3.0) == 0.0
    got = iteration_value_drop(0.5, 0.99, length, 0.0, 0.0)
    assert got == pytest.approx(_brute_drop(0.5, 0.99, length, 0.0))
    assert got <= 0.5 * length + 1e-9  # at most b per step left
    assert got < 0.5 / (1 - 0.99)


def test_ending_floor_charge_does_not_rise_while_the_floor_holds():
    off = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    with torch.no_grad():
        off.ending_reward_max.fill_(3.0)  # the best ending found pays 3
    # B / (1 - gamma) = 5 and 7.5 are above the floor 3: the charge stays 3
    assert terminal_charge(off, 0.5) == pytest.approx(3.0)
    assert terminal_charge(off, 0.75) == pytest.approx(3.0)
    # below it, the closed form's B / (1 - gamma) is the charge
    assert terminal_charge(off, 0.1) == pytest.approx(1.0)


def test_iteration_value_drop_bad_gamma():
    with pytest.raises(ValueError, match="gamma must be below 1"):
        iteration_value_drop(0.5, 1.0, 4, 0.0, 0.0)


# ------------------------------------------------------------ the trigger alone
def _measure(t, updates, probe, td=0.01, r=1.0, v=10.0):
    t.observe_convergence(
        updates=updates, probe_value=probe, td_error=td, reward_scale=r, value_scale=v
    )
    return t.ready()


def test_accept_fitted_counts_a_fall_of_the_td_errors_as_learning():
    for accept in (False, True):
        t = ConvergedTrigger(threshold=0.1, min_updates=10, accept_fitted=accept)
        assert not _measure(t, 1, 0.0, td=1.0)  # untrained: TD errors of a whole reward
        # fitted: TD errors small, but the probe values moved by 0.02 scales only
        assert _measure(t, 20, 0.2, td=0.01) is accept
    t = ConvergedTrigger(threshold=0.1, min_updates=10, accept_fitted=True)
    assert not _measure(
        t, 20, 0.2, td=0.01
    )  # never unfitted: small TD errors alone are not learning
    u = ConvergedTrigger(threshold=0.1, min_updates=10, accept_fitted=True)
    _measure(u, 1, 0.0, td=1.0)
    v = ConvergedTrigger(threshold=0.1, min_updates=10, accept_fitted=True)
    v.load_state_dict(u.state_dict())
    assert v.saw_unfitted and _measure(v, 20, 0.2, td=0.01)


def test_converged_new_options_bad_arguments():
    with pytest.raises(ValueError, match="value_drop"):
        ConvergedTrigger(value_drop="nope")
    with pytest.raises(ValueError, match="accept_fitted must be a bool"):
        ConvergedTrigger(accept_fitted=1)


# --------------------------------------------------------- inside DualCOIN
def _episode_batch(terminal_reward):
    """One episode of 4 steps: 3 paying 0, the last terminal."""
    n = 4
    done = torch.tensor([False, False, False, True]).reshape(n, 1)
    return TensorDict(
        {
            "observation": torch.randn(n, 3),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,)), 2),
            "next": {
                "observation": torch.randn(n, 3),
                "reward": torch.tensor([0.0, 0.0, 0.0, terminal_reward]).reshape(n, 1),
                "done": done,
                "terminated": done.clone(),
                "episode_reward": torch.full((n, 1), terminal_reward),
            },
        },
        batch_size=[n],
    )


@pytest.mark.parametrize("value_drop", ["closed-form", "horizon"])
def test_dual_coin_asks_the_drop_of_the_terminal_value_in_force(value_drop):
    torch.manual_seed(0)
    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    off = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=8, transform=off)
    coin = DualCOIN.from_loss(
        loss,
        rb,
        trigger=make_trigger(
            "converged",
            **{
                "threshold": 1e9,
                "min_updates": 0,
                "min_value_change": 0.0,
                "check_every": 1,
                "value_drop": value_drop,
            },
        ),
        bonus_rule=0.5,
        start=None,
    )
    for _ in range(5):
        batch = _episode_batch(0.3)
        coin.observe(batch)
        rb.extend(batch)
    coin.observe_loss(rb.sample())  # learning begins; the sample shows the ending 0.3
    assert coin.step() == pytest.approx(0.5)
    got = coin.trigger.drop_needed
    if value_drop == "closed-form":
        assert got == pytest.approx(0.5 / (1 - GAMMA))
    else:
        # B 0.1 -> 0.6: the charge stays at the ending floor 0.3 (below B / (1 - gamma));
        # episodes of 4 steps: 0.5 * mean_k (1 - 0.9^k) / 0.1
        assert got == pytest.approx(_brute_drop(0.5, GAMMA, 4, 0.0))
        assert got == pytest.approx(1.131125, rel=1e-5)
