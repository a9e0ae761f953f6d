"""RewardOffset: the env path, the replay-buffer path, specs, state and bad input."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.envs import GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_coin import RewardOffset


def transitions(n=6, terminated_at=(2,)):
    term = torch.zeros(n, 1, dtype=torch.bool)
    for i in terminated_at:
        term[i] = True
    return TensorDict(
        {
            "observation": torch.randn(n, 3),
            "action": torch.randint(2, (n,)),
            "next": {
                "observation": torch.randn(n, 3),
                "reward": torch.arange(n, dtype=torch.float32).unsqueeze(-1),
                "terminated": term,
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
                "done": term.clone(),
            },
        },
        batch_size=[n],
    )


def test_plain_offset_subtracts_b():
    t = RewardOffset(0.25)
    out = t(transitions())
    assert torch.equal(out["next", "reward"].squeeze(-1), torch.arange(6.0) - 0.25)


def test_terminal_correction_formula():
    gamma, b = 0.9, 0.5
    t = RewardOffset(b, terminal_correction=True, gamma=gamma)
    out = t(transitions(terminated_at=(1, 4)))["next", "reward"].squeeze(-1)
    expected = torch.arange(6.0) - b
    expected[[1, 4]] -= gamma * b / (1 - gamma)
    torch.testing.assert_close(out, expected)


def test_truncation_gets_no_correction():
    td = transitions(terminated_at=())
    td["next", "truncated"][3] = True
    td["next", "done"][3] = True
    t = RewardOffset(1.0, terminal_correction=True, gamma=0.99)
    out = t(td)["next", "reward"].squeeze(-1)
    torch.testing.assert_close(out, torch.arange(6.0) - 1.0)


def test_replay_buffer_path_keeps_storage_raw():
    t = RewardOffset(0.5, terminal_correction=True, gamma=0.9)
    rb = ReplayBuffer(storage=LazyTensorStorage(10), batch_size=6, transform=t)
    data = transitions()
    rb.extend(data)
    sample, info = rb.sample(return_info=True)
    raw = rb.storage[:6]
    assert torch.equal(raw["next", "reward"], data["next", "reward"])  # storage untouched
    # every sampled reward equals shift(raw) for the transition it came from
    shifted = t.shift(raw["next", "reward"], raw["next", "terminated"])
    torch.testing.assert_close(sample["next", "reward"], shifted[info["index"]])
    # raising the offset acts on all stored transitions at once
    t.offset.add_(1.0)
    full = t(rb.storage[:6].clone())
    torch.testing.assert_close(
        full["next", "reward"], t.shift(raw["next", "reward"], raw["next", "terminated"])
    )
    assert torch.equal(rb.storage[:6]["next", "reward"], data["next", "reward"])


def test_env_path_and_buffer_path_agree():
    base = GymEnv("CartPole-v1")
    env = TransformedEnv(base, StepCounter())
    env.append_transform(RewardSum())
    shifted_env = TransformedEnv(GymEnv("CartPole-v1"), StepCounter())
    shifted_env.append_transform(RewardOffset(0.3, terminal_correction=True, gamma=0.99))
    env.set_seed(1)
    shifted_env.set_seed(1)
    torch.manual_seed(0)
    actions = torch.randint(2, (60,))
    td_raw = env.reset()
    td_shift = shifted_env.reset()
    raw_steps, env_rewards = [], []
    for a in actions:
        td_raw["action"] = torch.nn.functional.one_hot(a, 2).bool()
        td_shift["action"] = td_raw["action"].clone()
        step_raw, td_raw = env.step_and_maybe_reset(td_raw)
        step_shift, td_shift = shifted_env.step_and_maybe_reset(td_shift)
        raw_steps.append(step_raw.clone())
        env_rewards.append(step_shift["next", "reward"].clone())
    batch = torch.stack(raw_steps)
    assert batch["next", "terminated"].any()  # the comparison covers a terminal step
    rb_out = RewardOffset(0.3, terminal_correction=True, gamma=0.99)(batch.clone())
    torch.testing.assert_close(rb_out["next", "reward"], torch.stack(env_rewards))


def test_env_specs_and_bounded_spec_shift():
    env = TransformedEnv(GymEnv("CartPole-v1"), RewardOffset(0.5))
    check_env_specs(env)
    t = RewardOffset(0.5, terminal_correction=True, gamma=0.5)
    spec = t._shift_spec(Bounded(low=-1.0, high=1.0, shape=(1,)))
    assert float(spec.space.low) == pytest.approx(-1.0 - 0.5 - 0.5)
    assert float(spec.space.high) == pytest.approx(0.5)
    assert isinstance(t._shift_spec(Unbounded(shape=(1,))), Unbounded)


def test_offset_is_a_buffer_in_state_dict_and_moves():
    t = RewardOffset(0.2)
    assert "offset" in t.state_dict()
    t.offset.add_(0.3)
    t2 = RewardOffset()
    t2.load_state_dict(t.state_dict())
    assert float(t2.offset) == pytest.approx(0.5)
    assert t.to(torch.float64).offset.dtype == torch.float64
    assert t.offset.ndim == 0


def test_offset_on_other_dtype_and_device_follows_reward():
    t = RewardOffset(1.0)
    td = transitions()
    td["next", "reward"] = td["next", "reward"].double()
    assert t(td)["next", "reward"].dtype == torch.float64


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(terminal_correction=True), "gamma"),
        (dict(gamma=1.0), "gamma"),
        (dict(gamma=-0.1), "gamma"),
        (dict(offset=float("nan")), "finite"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RewardOffset(**kwargs)


def test_missing_keys_are_named():
    t = RewardOffset(1.0, terminal_correction=True, gamma=0.9)
    td = transitions()
    del td["next", "terminated"]
    with pytest.raises(KeyError, match="terminated"):
        t(td)
    t2 = RewardOffset(1.0, in_keys=["cost"])
    with pytest.raises(KeyError, match="cost"):
        t2(transitions())
