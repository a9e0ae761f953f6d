"""RewardOffset: the env path, the replay-buffer path, specs, state and bad input."""

import _transform_envs as envs
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import (
    Bounded,
    Composite,
    LazyTensorStorage,
    ReplayBuffer,
    TensorDictReplayBuffer,
    Unbounded,
)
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
    t = RewardOffset(0.25, terminal="plain")
    out = t(transitions())
    assert torch.equal(out["next", "reward"].squeeze(-1), torch.arange(6.0) - 0.25)


def test_terminal_correction_formula():
    gamma, b = 0.9, 0.5
    t = RewardOffset(b, terminal="closed-form", gamma=gamma)
    out = t(transitions(terminated_at=(1, 4)))["next", "reward"].squeeze(-1)
    expected = torch.arange(6.0) - b
    expected[[1, 4]] -= gamma * b / (1 - gamma)
    torch.testing.assert_close(out, expected)


def test_truncation_gets_no_correction():
    td = transitions(terminated_at=())
    td["next", "truncated"][3] = True
    td["next", "done"][3] = True
    t = RewardOffset(1.0, terminal="closed-form", gamma=0.99)
    out = t(td)["next", "reward"].squeeze(-1)
    torch.testing.assert_close(out, torch.arange(6.0) - 1.0)


def test_replay_buffer_path_keeps_storage_raw():
    t = RewardOffset(0.5, terminal="closed-form", gamma=0.9)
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
    shifted_env.append_transform(RewardOffset(0.3, terminal="closed-form", gamma=0.99))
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
    rb_out = RewardOffset(0.3, terminal="closed-form", gamma=0.99)(batch.clone())
    torch.testing.assert_close(rb_out["next", "reward"], torch.stack(env_rewards))


def test_env_specs_and_bounded_spec_shift():
    env = TransformedEnv(GymEnv("CartPole-v1"), RewardOffset(0.5, terminal="plain"))
    check_env_specs(env)
    t = RewardOffset(0.5, terminal="closed-form", gamma=0.5)
    spec = t._shift_spec(Bounded(low=-1.0, high=1.0, shape=(1,)))
    assert float(spec.space.low) == pytest.approx(-1.0 - 0.5 - 0.5)
    assert float(spec.space.high) == pytest.approx(0.5)
    assert isinstance(t._shift_spec(Unbounded(shape=(1,))), Unbounded)


def test_offset_is_a_buffer_in_state_dict_and_moves():
    t = RewardOffset(0.2, terminal="plain")
    assert "offset" in t.state_dict()
    t.offset.add_(0.3)
    t2 = RewardOffset(terminal="plain")
    t2.load_state_dict(t.state_dict())
    assert float(t2.offset) == pytest.approx(0.5)
    assert t.to(torch.float64).offset.dtype == torch.float64
    assert t.offset.ndim == 0


def test_offset_on_other_dtype_and_device_follows_reward():
    t = RewardOffset(1.0, terminal="plain")
    td = transitions()
    td["next", "reward"] = td["next", "reward"].double()
    assert t(td)["next", "reward"].dtype == torch.float64


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(terminal_correction=True), "terminal='closed-form'"),
        (dict(terminal="absorbing", gamma=0.9), "experimental"),
        (dict(terminal="plain", cap="median"), "cap"),
        (dict(terminal="closed-form", ending_floor=True), "ending_floor"),
        (dict(gamma=1.0), "gamma"),
        (dict(gamma=-0.1), "gamma"),
        (dict(offset=float("nan")), "finite"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RewardOffset(**kwargs)


def test_missing_keys_are_named():
    t = RewardOffset(1.0, terminal="closed-form", gamma=0.9)
    td = transitions()
    del td["next", "terminated"]
    with pytest.raises(KeyError, match="terminated"):
        t(td)
    t2 = RewardOffset(1.0, in_keys=["cost"], terminal="plain")
    with pytest.raises(KeyError, match="cost"):
        t2(transitions())


# --------------------------------------------------------------------------------------
# TorchRL's transform test template: env checks, no env, compose, env, model, buffer,
# inverse; then the reward spec for leaf and Composite, Bounded and Unbounded specs.
# --------------------------------------------------------------------------------------
GAMMA = 0.9
B = 0.5
TERMINAL_EXTRA = GAMMA * B / (1 - GAMMA)  # 4.5


def expected_shift(reward, terminated, b=B, terminal=True):
    extra = GAMMA * b / (1 - GAMMA) if terminal else 0.0
    return reward - b - terminated.to(reward.dtype) * extra


def make_offset(out_keys=None):
    return RewardOffset(B, terminal="closed-form", gamma=GAMMA, out_keys=out_keys)


def make_offset_new_key():
    return make_offset(out_keys=["shifted_reward"])


class TestRewardOffsetTemplate:
    @pytest.mark.parametrize("out_keys", [None, ["shifted_reward"]])
    @pytest.mark.parametrize("bounded", [False, True])
    def test_single_trans_env_check(self, out_keys, bounded):
        env = envs.transformed(lambda: make_offset(out_keys), bounded=bounded)
        check_env_specs(env)
        out_key = "reward" if out_keys is None else "shifted_reward"
        assert out_key in env.full_reward_spec
        if out_keys is not None:  # the raw reward keeps its own spec
            assert env.full_reward_spec["reward"] == envs.bridge(bounded).full_reward_spec["reward"]

    def test_serial_trans_env_check(self):
        env = envs.serial_of_transformed(make_offset_new_key, bounded=True)
        try:
            check_env_specs(env)
            low = env.full_reward_spec["shifted_reward"].space.low
            assert torch.allclose(low, torch.full((2, 1), envs.REWARD_LOW - B - TERMINAL_EXTRA))
        finally:
            env.close()

    def test_parallel_trans_env_check(self):
        env = envs.parallel_of_transformed(make_offset_new_key, bounded=True)
        try:
            check_env_specs(env)
            td = env.rollout(20, break_when_any_done=False)
            torch.testing.assert_close(
                td["next", "shifted_reward"],
                expected_shift(td["next", "reward"], td["next", "terminated"]),
            )
        finally:
            env.close()

    def test_trans_serial_env_check(self):
        env = envs.transformed_serial(make_offset(), bounded=True)
        try:
            check_env_specs(env)
            torch.manual_seed(0)
            td = env.rollout(20, break_when_any_done=False)
            raw = td["next", "reward"] + B + td["next", "terminated"].float() * TERMINAL_EXTRA
            assert set(raw.flatten().tolist()) <= set(envs.BRIDGE_REWARDS)
            assert td["next", "terminated"].any()
        finally:
            env.close()

    def test_trans_parallel_env_check(self):
        env = envs.transformed_parallel(make_offset_new_key(), bounded=True)
        try:
            check_env_specs(env)
            td = env.rollout(20, break_when_any_done=False)
            torch.testing.assert_close(
                td["next", "shifted_reward"],
                expected_shift(td["next", "reward"], td["next", "terminated"]),
            )
        finally:
            env.close()

    def test_transform_no_env(self):
        data = envs.transitions([1.0, 2.0, -3.0], terminated=[False, True, False])
        out = make_offset()(data)
        assert out is data  # in place, as TorchRL transforms do
        torch.testing.assert_close(
            out["next", "reward"].squeeze(-1), torch.tensor([0.5, 1.5 - TERMINAL_EXTRA, -3.5])
        )
        # a key given with its "next" prefix means the same entry
        data = envs.transitions([1.0, 2.0])
        RewardOffset(B, in_keys=[("next", "reward")], terminal="plain")(data)
        torch.testing.assert_close(data["next", "reward"].squeeze(-1), torch.tensor([0.5, 1.5]))

    def test_transform_compose(self):
        from torchrl.envs import Compose, RewardScaling

        t = Compose(
            RewardOffset(1.0, terminal="plain"),
            RewardScaling(loc=0.0, scale=2.0, in_keys=[("next", "reward")]),
        )
        out = t(envs.transitions([1.0, 3.0, -1.0]))
        torch.testing.assert_close(
            out["next", "reward"].squeeze(-1), torch.tensor([0.0, 4.0, -4.0])
        )
        # in an env, the episode return is summed from the shifted rewards
        env = TransformedEnv(envs.bridge(), Compose(make_offset(), RewardSum()))
        check_env_specs(env)
        torch.manual_seed(0)
        td = env.rollout(30)  # stops at the first episode end
        torch.testing.assert_close(td["next", "episode_reward"][-1], td["next", "reward"].sum(0))

    def test_transform_env(self):
        raw, out = envs.paired_rollouts(make_offset())
        assert raw["next", "terminated"].any() and (~raw["next", "terminated"]).any()
        torch.testing.assert_close(
            out["next", "reward"],
            expected_shift(raw["next", "reward"], raw["next", "terminated"]),
        )
        # reset is untouched: no reward appears at reset
        env = TransformedEnv(envs.bridge(), make_offset())
        assert "reward" not in env.reset()

    def test_transform_model(self):
        from tensordict.nn import TensorDictModule, TensorDictSequential

        double = TensorDictModule(
            lambda r: 2 * r, in_keys=[("next", "reward")], out_keys=[("next", "doubled")]
        )
        model = TensorDictSequential(RewardOffset(1.0, terminal="plain"), double)
        out = model(envs.transitions([1.0, 4.0]))
        torch.testing.assert_close(out["next", "doubled"].squeeze(-1), torch.tensor([0.0, 6.0]))
        model = torch.nn.Sequential(RewardOffset(1.0, terminal="plain"), torch.nn.Identity())
        out = model(envs.transitions([1.0, 4.0]))
        torch.testing.assert_close(out["next", "reward"].squeeze(-1), torch.tensor([0.0, 3.0]))

    @pytest.mark.parametrize("rbclass", [ReplayBuffer, TensorDictReplayBuffer])
    def test_transform_rb(self, rbclass):
        rb = rbclass(storage=LazyTensorStorage(10), batch_size=8)
        rb.append_transform(make_offset_new_key())
        data = envs.transitions(torch.arange(8.0), terminated=torch.arange(8) % 3 == 0)
        rb.extend(data)
        sample = rb.sample()
        raw = rb.storage[torch.arange(8)]
        assert torch.equal(raw["next", "reward"], data["next", "reward"])  # storage untouched
        assert "shifted_reward" not in raw["next"]
        # each sampled transition: raw reward kept, shifted reward beside it
        torch.testing.assert_close(
            sample["next", "shifted_reward"],
            expected_shift(sample["next", "reward"], sample["next", "terminated"]),
        )
        assert set(sample["next", "reward"].flatten().tolist()) <= set(range(8))

    def test_transform_inverse(self):
        t = make_offset()
        assert not t.in_keys_inv
        data = envs.transitions([1.0, 2.0], terminated=[False, True])
        assert torch.equal(t.inv(data.clone())["next", "reward"], data["next", "reward"])
        rb = ReplayBuffer(storage=LazyTensorStorage(4), transform=t)
        rb.extend(data)  # extend runs the inverse: the storage keeps raw rewards
        assert torch.equal(rb.storage[torch.arange(2)]["next", "reward"], data["next", "reward"])


class TestRewardOffsetSpecs:
    @pytest.mark.parametrize("b", [0.5, -0.5])
    @pytest.mark.parametrize("composite", [False, True])
    def test_bounded_bounds_shift(self, b, composite):
        t = RewardOffset(b, terminal="closed-form", gamma=GAMMA)
        leaf = Bounded(low=-1.0, high=2.0, shape=(1,))
        spec = Composite(reward=leaf) if composite else leaf
        out = t.transform_reward_spec(spec)
        out = out["reward"] if composite else out
        assert isinstance(out, Bounded)
        extra = GAMMA * abs(b) / (1 - GAMMA)
        low = -1.0 - b - (extra if b > 0 else 0.0)
        high = 2.0 - b + (extra if b < 0 else 0.0)
        assert float(out.space.low) == pytest.approx(low)
        assert float(out.space.high) == pytest.approx(high)
        # both extremes of shift() lie inside the new bounds, the next float outside does not
        extremes = t.shift(torch.tensor([[-1.0], [2.0]]), torch.tensor([[b > 0], [b < 0]]))
        assert out.is_in(extremes[:1]) and out.is_in(extremes[1:])
        assert not out.is_in(extremes[:1] - 1e-3) and not out.is_in(extremes[1:] + 1e-3)

    @pytest.mark.parametrize("composite", [False, True])
    def test_unbounded_stays_unbounded(self, composite):
        leaf = Unbounded(shape=(1,), dtype=torch.float64)
        spec = Composite(reward=leaf) if composite else leaf
        out = make_offset().transform_reward_spec(spec)
        out = out["reward"] if composite else out
        assert isinstance(out, Unbounded)
        assert out.shape == (1,) and out.dtype == torch.float64

    def test_composite_new_key_registered_raw_kept(self):
        raw = Bounded(low=-1.0, high=1.0, shape=(1,))
        out = make_offset_new_key().transform_reward_spec(Composite(reward=raw.clone()))
        assert set(out.keys()) == {"reward", "shifted_reward"}
        assert out["reward"] == raw
        assert float(out["shifted_reward"].space.low) == pytest.approx(-1.0 - B - TERMINAL_EXTRA)
        assert float(out["shifted_reward"].space.high) == pytest.approx(1.0 - B)

    def test_nested_key(self):
        spec = Composite(agent=Composite(reward=Bounded(low=0.0, high=1.0, shape=(1,))))
        out = RewardOffset(
            1.0, in_keys=[("agent", "reward")], terminal="plain"
        ).transform_reward_spec(spec)
        assert float(out["agent", "reward"].space.low) == pytest.approx(-1.0)

    def test_missing_key_in_composite_is_named(self):
        spec = Composite(reward=Unbounded(shape=(1,)))
        with pytest.raises(KeyError, match="cost"):
            RewardOffset(1.0, in_keys=["cost"], terminal="plain").transform_reward_spec(spec)

    def test_env_rewards_stay_inside_the_bounded_spec(self):
        _, out = envs.paired_rollouts(make_offset(), steps=60, bounded=True)
        env = TransformedEnv(envs.bridge(bounded=True), make_offset())
        spec = env.full_reward_spec["reward"]
        assert float(spec.space.low) == pytest.approx(envs.REWARD_LOW - B - TERMINAL_EXTRA)
        assert spec.is_in(out["next", "reward"])  # every step, terminal falls included
        assert float(out["next", "reward"].min()) == pytest.approx(float(spec.space.low))

    def test_uncached_env_spec_follows_the_offset(self):
        t = make_offset()
        env = TransformedEnv(envs.bridge(bounded=True), t, cache_specs=False)
        t.offset.fill_(2.0)
        low = float(env.full_reward_spec["reward"].space.low)
        assert low == pytest.approx(envs.REWARD_LOW - 2.0 - GAMMA * 2.0 / (1 - GAMMA))
        check_env_specs(env)


def test_the_default_is_the_recommended_capped_value_and_needs_no_gamma_to_build():
    t = RewardOffset()
    assert (t.terminal, t.cap, t.ending_floor, t.gamma) == ("capped", "median", True, None)
    assert float(t.offset) == 0.0
    plain = RewardOffset(0.5, terminal="plain")  # the constant shift, one argument away
    assert (plain.cap, plain.ending_floor) == ("largest", False)
    shifted = plain(transitions())["next", "reward"].reshape(-1)
    torch.testing.assert_close(shifted, torch.arange(6.0) - 0.5)  # rewards 0..5


def test_a_terminal_value_without_gamma_raises_naming_the_fix():
    t = RewardOffset(1.0, terminal="closed-form")
    with pytest.raises(ValueError, match="pass gamma="):
        t(transitions())  # a terminal transition at index 2
    quiet = t(transitions(terminated_at=()))["next", "reward"].reshape(-1)
    torch.testing.assert_close(quiet, torch.arange(6.0) - 1.0)  # no terminal: no gamma needed
    with pytest.raises(ValueError, match="pass gamma="):
        t.transform_reward_spec(Bounded(low=-1.0, high=1.0, shape=(1,)))
    t.gamma = 0.9  # what DualCOIN does for an offset without one
    torch.testing.assert_close(
        t(transitions())["next", "reward"].reshape(-1)[2], torch.tensor(-8.0)
    )
    with pytest.raises(ValueError, match="gamma must be in"):
        t.gamma = 1.0


def test_dual_coin_gives_the_offset_its_gamma_only_once_every_argument_passed():
    from torchrl_coin import DualCOIN

    t = RewardOffset()
    with pytest.raises(ValueError, match="num_states"):
        DualCOIN(t, None, None, gamma=0.9, bonus_rule=0.5, trigger="one-shot", num_states=0)
    assert t.gamma is None
    DualCOIN(t, None, None, gamma=0.9, bonus_rule=0.5, trigger="one-shot", start=None)
    assert t.gamma == 0.9
    with pytest.raises(ValueError, match="differs from the RewardOffset's"):
        DualCOIN(t, None, None, gamma=0.8, bonus_rule=0.5, trigger="one-shot")
