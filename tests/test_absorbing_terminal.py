"""The experimental learned absorbing terminal value (``AbsorbingRewardOffset``): its lag and
Lemma 2 at convergence; the public ``RewardOffset`` refuses it."""

import pytest
import torch
from _offset_batches import controller, transitions
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_coin import RewardOffset
from torchrl_coin.experimental import AbsorbingRewardOffset

GAMMA = 0.9


def test_absorbing_update_is_the_self_loop_backup_with_target_lag():
    # one update: V_target <- (1 - tau) V_target + tau * (-B + gamma * V_target)
    off = AbsorbingRewardOffset(2.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.1)
    v = 0.0
    for _ in range(7):
        v = (1 - 0.1) * v + 0.1 * (-2.0 + GAMMA * v)
        off.update_absorbing(1)
        assert float(off.absorbing_value) == pytest.approx(v, rel=1e-5)
    # k updates at once: the closed form equals k single steps
    other = AbsorbingRewardOffset(2.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.1)
    other.update_absorbing(7)
    assert float(other.absorbing_value) == pytest.approx(float(off.absorbing_value), rel=1e-5)


def test_absorbing_value_converges_to_the_closed_form_and_lags_a_raised_offset():
    off = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.05)
    closed = RewardOffset(1.0, terminal="closed-form", gamma=GAMMA)
    off.update_absorbing(100_000)
    assert float(off.absorbing_value) == pytest.approx(-1.0 / (1 - GAMMA), rel=1e-5)
    batch = transitions([1.0, 5.0], [False, True])
    a = off(batch.clone())["next", "reward"]
    c = closed(batch.clone())["next", "reward"]
    torch.testing.assert_close(a, c)  # at convergence: exactly the closed form
    # a raised offset: the non-terminal shift moves at once, the terminal value lags
    off.offset.add_(1.0)
    off.update_absorbing(1)
    assert float(off.absorbing_value) > -2.0 / (1 - GAMMA) + 1.0
    assert float(off.absorbing_value) < -1.0 / (1 - GAMMA)


def test_terminal_modes_on_one_batch():
    batch = transitions([1.0, 1.0], [False, True])
    plain = RewardOffset(0.5, terminal="plain", gamma=GAMMA)(batch.clone())
    plain = plain["next", "reward"].squeeze(-1)
    closed = RewardOffset(0.5, terminal="closed-form", gamma=GAMMA)(batch.clone())
    absorbing = AbsorbingRewardOffset(0.5, terminal="absorbing", gamma=GAMMA)(batch.clone())
    torch.testing.assert_close(plain, torch.tensor([0.5, 0.5]))
    torch.testing.assert_close(
        closed["next", "reward"].squeeze(-1), torch.tensor([0.5, 0.5 - GAMMA * 0.5 / (1 - GAMMA)])
    )
    # a fresh absorbing value is 0: at the start it pays what the plain offset pays
    torch.testing.assert_close(absorbing["next", "reward"].squeeze(-1), plain)


def test_absorbing_n_step_bootstrap_is_discounted_by_gamma_to_the_k():
    off = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.5)
    off.update_absorbing(3)
    v = float(off.absorbing_value)
    batch = transitions([2.0], [True])
    batch["steps_to_next_obs"] = torch.tensor([[3]])
    out = float(off(batch)["next", "reward"])
    expected = 2.0 - 1.0 * (1 - GAMMA**3) / (1 - GAMMA) + GAMMA**3 * v
    assert out == pytest.approx(expected, rel=1e-5)


def test_lemma2_holds_at_convergence_with_the_absorbing_value():
    """Q-iteration on a 2-state episodic MDP: with the converged absorbing value every
    Q-value moves by exactly B / (1 - gamma); the plain offset changes the greedy action."""
    # state 0: action 0 ends the episode with reward 1; action 1 goes to state 1 with 0
    # state 1: action 0 ends with reward 3; action 1 stays with reward 0
    B = 2.0
    off = AbsorbingRewardOffset(B, terminal="absorbing", gamma=GAMMA, absorbing_tau=1.0)
    off.update_absorbing(10_000)

    def q_iteration(shift):
        q = torch.zeros(2, 2)
        for _ in range(2_000):
            new = torch.empty(2, 2)
            new[0, 0] = shift(1.0, True)
            new[0, 1] = shift(0.0, False) + GAMMA * q[1].max()
            new[1, 0] = shift(3.0, True)
            new[1, 1] = shift(0.0, False) + GAMMA * q[1].max()
            q = new
        return q

    def shifted(transform):
        def f(r, term):
            return float(transform.shift(torch.tensor([r]), torch.tensor([term])))

        return f

    raw = q_iteration(lambda r, term: r)
    absorbing = q_iteration(shifted(off))
    torch.testing.assert_close(absorbing, raw - B / (1 - GAMMA), rtol=1e-4, atol=1e-4)
    plain = q_iteration(shifted(RewardOffset(B, terminal="plain")))
    assert raw[0].argmax() == 1 and plain[0].argmax() == 0  # plain: ending early pays


def test_absorbing_in_a_replay_buffer_keeps_storage_raw():
    off = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA)
    rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=2, transform=off)
    rb.extend(transitions([1.0, 2.0], [False, True]))
    rb.sample()
    torch.testing.assert_close(
        rb.storage[:]["next", "reward"].squeeze(-1), torch.tensor([1.0, 2.0])
    )
    sd = off.state_dict()
    assert "absorbing_value" in sd


def test_bad_terminal_arguments():
    with pytest.raises(ValueError, match="terminal must be one of"):
        RewardOffset(terminal="sometimes", gamma=GAMMA)
    with pytest.raises(ValueError, match="pass gamma="):
        AbsorbingRewardOffset(terminal="absorbing")
    with pytest.raises(ValueError, match="absorbing_tau"):
        AbsorbingRewardOffset(terminal="absorbing", gamma=GAMMA, absorbing_tau=0.0)
    with pytest.raises(ValueError, match="spelled terminal='closed-form'"):
        RewardOffset(terminal_correction=True, gamma=GAMMA)
    with pytest.raises(ValueError, match="spelled terminal='closed-form'"):
        AbsorbingRewardOffset(terminal_correction=True, terminal="absorbing", gamma=GAMMA)
    assert RewardOffset(terminal="closed-form", gamma=GAMMA).terminal == "closed-form"


def test_absorbing_refuses_the_env_path():
    off = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA)
    with pytest.raises(ValueError, match="replay buffer"):
        off._call(TensorDict({"reward": torch.ones(1), "terminated": torch.ones(1, dtype=bool)}))


def test_terminal_clock_advances_the_absorbing_value_once_per_sampled_terminal():
    """``absorbing_clock="terminals"``: a batch with k terminal transitions is k updates of
    the absorbing value, a batch without any leaves it where it is (a rarely reached goal
    keeps a network's start value); the default clock counts learner updates."""

    def make(clock):
        off = AbsorbingRewardOffset(
            1.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.1, absorbing_clock=clock
        )
        return controller(off, GAMMA), off

    batch = transitions([1.0, 1.0, 1.0, 1.0], [False, True, False, True])
    quiet = transitions([1.0, 1.0], [False, False])
    coin, off = make("terminals")
    coin.observe_loss(quiet)
    assert float(off.absorbing_value) == 0.0  # no terminal transition sampled
    coin.observe_loss(batch)
    ref = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.1)
    ref.update_absorbing(2)
    assert float(off.absorbing_value) == pytest.approx(float(ref.absorbing_value), rel=1e-6)
    with pytest.raises(ValueError, match="observe_loss\\(sample\\)"):
        coin.observe_loss()
    per_update, off_u = make("updates")
    per_update.observe_loss(quiet)
    assert float(off_u.absorbing_value) < 0.0  # one update, whatever the batch holds
    with pytest.raises(ValueError, match="absorbing_clock"):
        AbsorbingRewardOffset(1.0, terminal="closed-form", gamma=GAMMA, absorbing_clock="terminals")
    with pytest.raises(ValueError, match="absorbing_clock"):
        AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA, absorbing_clock="episodes")
    # "batches": one update per sampled batch that holds a terminal transition, however many
    batches, off_b = make("batches")
    batches.observe_loss(quiet)
    assert float(off_b.absorbing_value) == 0.0
    batches.observe_loss(batch)  # two terminal transitions: one update
    one = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.1)
    one.update_absorbing(1)
    assert float(off_b.absorbing_value) == pytest.approx(float(one.absorbing_value), rel=1e-6)


def test_the_public_offset_refuses_the_experimental_options_naming_their_class():
    with pytest.raises(ValueError, match=r"experimental\.AbsorbingRewardOffset"):
        RewardOffset(terminal="absorbing", gamma=GAMMA)
    with pytest.raises(ValueError, match=r"absorbing_tau.*AbsorbingRewardOffset"):
        RewardOffset(1.0, terminal="capped", gamma=GAMMA, absorbing_tau=0.5)
    with pytest.raises(ValueError, match=r"iteration_charge"):
        RewardOffset(terminal="capped", gamma=GAMMA, iteration_charge=True)
    assert "absorbing_tau" not in __import__("inspect").signature(RewardOffset).parameters
    # the experimental class takes them, with the same behaviour as before
    off = AbsorbingRewardOffset(1.0, terminal="absorbing", gamma=GAMMA, absorbing_tau=0.5)
    off.update_absorbing(1)
    assert float(off.absorbing_value) == pytest.approx(-0.5)
