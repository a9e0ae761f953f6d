"""``RewardOffset(terminal="capped", cap="largest", ending_floor=False)``: the absorbing state
charged at most the per-step reward."""

import pytest
import torch
from _offset_batches import controller, transitions, written
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_coin import RewardOffset

GAMMA = 0.9


def _offset(offset, mode):
    """The offset of ``mode``; the capped one with the largest per-step reward, no floor."""
    extra = {"cap": "largest", "ending_floor": False} if mode == "capped" else {}
    return RewardOffset(offset, terminal=mode, gamma=GAMMA, **extra)


def _shift(mode, offset, batch):
    return written(_offset(offset, mode), batch.clone())["next", "reward"]


def test_capped_is_the_closed_form_within_the_per_step_reward_and_plain_without_one():
    dense = transitions([1.0, 1.0, 1.0], [False, True, False])  # +1 per step, ends in failure
    for b in (0.3, 1.0):  # B <= c = 1: exactly the closed form
        torch.testing.assert_close(_shift("capped", b, dense), _shift("closed-form", b, dense))
    sparse = transitions([0.0, 0.0, 0.9], [False, False, True])  # a goal, nothing per step
    step_cost = transitions([-1.0, -1.0, -1.0], [False, False, True])  # MountainCar-like
    for batch in (sparse, step_cost):  # c = 0: exactly the plain offset
        torch.testing.assert_close(_shift("capped", 0.7, batch), _shift("plain", 0.7, batch))


def test_capped_charges_the_absorbing_state_min_of_offset_and_cap():
    off = RewardOffset(2.5, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    out = written(off, transitions([1.0, 4.0], [False, True]))["next", "reward"].squeeze(-1)
    # the cap is the non-terminal reward (1), not the terminal one (4)
    assert float(off.step_reward_cap) == 1.0
    expected_terminal = 4.0 - 2.5 + GAMMA * (-min(2.5, 1.0) / (1 - GAMMA))
    torch.testing.assert_close(out, torch.tensor([1.0 - 2.5, expected_terminal]))
    assert float(off.terminal_value()) == pytest.approx(-1.0 / (1 - GAMMA))
    # the cap only grows, ignores non-finite rewards and never goes below 0
    written(off, transitions([0.5, float("inf"), -3.0], [False, False, False]))
    assert float(off.step_reward_cap) == 1.0
    fresh = RewardOffset(1.0, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    written(fresh, transitions([-2.0], [False]))
    assert float(fresh.step_reward_cap) == 0.0


def _greedy_values(mode, offset, steps=3000):
    """Q-iteration on a one-state task: action 0 pays +1 and stays, action 1 pays +1 and
    ends the episode (CartPole's choice between standing and falling)."""
    off = _offset(offset, mode)
    stay, fall = transitions([1.0], [False]), transitions([1.0], [True])
    off.inv(stay), off.inv(fall)  # both are in the buffer
    r_stay = float(off(stay)["next", "reward"])
    r_fall = float(off(fall)["next", "reward"])
    v = 0.0
    for _ in range(steps):
        q = (r_stay + GAMMA * v, r_fall)
        v = max(q)
    return q


@pytest.mark.parametrize("offset", [0.5, 1.5, 1.9])
def test_capped_keeps_failure_worse_than_staying_alive_where_plain_flips_it(offset):
    q_raw = _greedy_values("plain", 0.0)
    assert q_raw[0] > q_raw[1]  # raw task: stay
    q_capped = _greedy_values("capped", offset)
    assert q_capped[0] > q_capped[1]
    if offset > 1.0:  # plain pays for ending once B exceeds the reward
        q_plain = _greedy_values("plain", offset)
        assert q_plain[1] > q_plain[0]


def test_capped_n_step_rewards_count_as_their_mean_per_step_reward():
    off = RewardOffset(3.0, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    k = 3
    batch = transitions([2.0 * (1 - GAMMA**k) / (1 - GAMMA)], [False])  # 2 per step for 3 steps
    batch["steps_to_next_obs"] = torch.tensor([[k]])
    written(off, batch)
    assert float(off.step_reward_cap) == pytest.approx(2.0, rel=1e-5)
    term = transitions([5.0], [True])
    term["steps_to_next_obs"] = torch.tensor([[k]])
    out = float(off(term)["next", "reward"])
    expected = 5.0 - 3.0 * (1 - GAMMA**k) / (1 - GAMMA) + GAMMA**k * (-2.0 / (1 - GAMMA))
    assert out == pytest.approx(expected, rel=1e-5)


def test_capped_in_a_replay_buffer_keeps_storage_raw_and_its_cap_in_state_dict():
    off = RewardOffset(1.5, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=off)
    rb.extend(transitions([1.0, 1.0, 1.0, 1.0], [False, True, False, True]))
    assert float(off.step_reward_cap) == 1.0  # gathered as the data was written
    assert torch.equal(rb.storage[:]["next", "reward"], torch.ones(4, 1))  # storage untouched
    restored = RewardOffset(1.5, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    restored.load_state_dict(off.state_dict())
    assert float(restored.step_reward_cap) == 1.0


def test_capped_in_an_env_tracks_the_cap_per_step():
    off = RewardOffset(2.0, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    step = TensorDict({"reward": torch.tensor([0.5]), "terminated": torch.tensor([False])})
    assert float(off._call(step)["reward"]) == pytest.approx(-1.5)
    end = TensorDict({"reward": torch.tensor([0.5]), "terminated": torch.tensor([True])})
    assert float(off._call(end)["reward"]) == pytest.approx(-1.5 + GAMMA * -0.5 / (1 - GAMMA))


def test_capped_needs_gamma_only_for_terminal_transitions_and_the_controller_sets_it():
    off = RewardOffset(1.0)  # the default: capped, no gamma yet
    batch = transitions([2.0, 3.0], [False, False])
    off.inv(batch)
    torch.testing.assert_close(
        off(batch.clone())["next", "reward"].reshape(-1), torch.tensor([1.0, 2.0])
    )
    with pytest.raises(ValueError, match="pass gamma=<the loss's gamma>, or build the controller"):
        off(transitions([2.0, 3.0], [False, True]))
    coin = controller(off, GAMMA)  # DualCOIN.from_loss gives it the loss's gamma
    assert off.gamma == GAMMA and coin.gamma == GAMMA
    shifted = off(transitions([2.0, 3.0], [False, True]))["next", "reward"].reshape(-1)
    closed = RewardOffset(1.0, terminal="closed-form", gamma=GAMMA)  # B <= c: the closed form
    torch.testing.assert_close(
        shifted, closed(transitions([2.0, 3.0], [False, True]))["next", "reward"].reshape(-1)
    )


def test_capped_needs_the_terminal_flag():
    off = RewardOffset(1.0, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    with pytest.raises(KeyError, match="terminal flag"):
        off(TensorDict({"next": {"reward": torch.ones(2, 1)}}, batch_size=[2]))


def test_the_replay_buffer_checkpoints_the_cap_and_old_controller_checkpoints_load_it():
    def make():
        off = RewardOffset(1.0, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
        return controller(off, GAMMA), off

    coin, _off = make()
    coin.replay_buffer.extend(transitions([0.75], [False]))
    assert coin.metrics()["coin/step_reward_cap"] == pytest.approx(0.75)
    assert "step_reward_cap" not in coin.state_dict()  # the transform owns it
    other, other_off = make()
    other.replay_buffer.load_state_dict(coin.replay_buffer.state_dict())
    other.load_state_dict(coin.state_dict())
    assert float(other_off.step_reward_cap) == pytest.approx(0.75)
    # a controller checkpoint from when it held a copy of the cap still restores it
    old, old_off = make()
    old.load_state_dict({**coin.state_dict(), "step_reward_cap": torch.tensor(0.5)})
    assert float(old_off.step_reward_cap) == pytest.approx(0.5)


def test_a_state_dict_from_before_the_learned_values_loads():
    """Checkpoints written before ``absorbing_value`` and ``step_reward_cap`` existed hold
    only the offset: they load, strictly, with both at a fresh transform's 0."""
    off = RewardOffset(1.0, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    written(off, transitions([0.5], [False]))
    off.load_state_dict({"offset": torch.tensor(2.0)})
    assert float(off.offset) == 2.0
    assert float(off.step_reward_cap) == 0.0 and float(off.absorbing_value) == 0.0
    with pytest.raises(RuntimeError, match="Unexpected"):
        off.load_state_dict({"offset": torch.tensor(2.0), "surprise": torch.tensor(1.0)})
