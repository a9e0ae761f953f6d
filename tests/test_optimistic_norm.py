"""OptimisticRewardNormalization: r' = r / |r_first| + (gamma - 1) (Machado et al. 2015)."""

from __future__ import annotations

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
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_coin import RewardOffset
from torchrl_coin.transforms.optimistic_norm import OptimisticRewardNormalization


def batch(rewards):
    r = torch.as_tensor(rewards, dtype=torch.float32).reshape(-1, 1)
    return TensorDict({"next": {"reward": r}}, batch_size=[r.shape[0]])


def test_scale_is_the_first_nonzero_reward_in_collection_order():
    norm = OptimisticRewardNormalization(0.99)
    norm.observe(torch.zeros(5))
    assert not bool(norm.seen) and float(norm.scale) == 1.0
    norm.observe(batch([0.0, -4.0, 10.0]))
    assert float(norm.scale) == 4.0
    norm.observe(batch([100.0]))  # later rewards never change it
    assert float(norm.scale) == 4.0


def test_shift_lowers_values_by_one_normalised_unit():
    gamma = 0.9
    norm = OptimisticRewardNormalization(gamma)
    norm.observe(torch.tensor([2.0]))
    out = norm(batch([2.0, 0.0, -1.0]))["next", "reward"].squeeze(-1)
    assert torch.allclose(out, torch.tensor([1.0, 0.0, -0.5]) + (gamma - 1))
    # a constant reward r gives value r / (1 - gamma); normalised: (r/s + gamma - 1) / (1 - gamma)
    r, s = 2.0, 2.0
    v_norm = (r / s + gamma - 1) / (1 - gamma)
    assert v_norm == pytest.approx(r / s / (1 - gamma) - 1.0)


def test_replay_buffer_storage_is_untouched():
    norm = OptimisticRewardNormalization(0.5)
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=norm, batch_size=4)
    data = batch([3.0, 3.0, 3.0, 3.0])
    rb.extend(data)
    norm.observe(data)
    sample = rb.sample()
    assert torch.allclose(sample["next", "reward"], torch.full((4, 1), 1.0 - 0.5))
    assert torch.equal(rb.storage[torch.arange(4)]["next", "reward"], torch.full((4, 1), 3.0))


def test_env_path_normalises_and_fixes_the_scale():
    from torchrl.envs import TransformedEnv

    from torchrl_coin.training import make_env

    norm = OptimisticRewardNormalization(0.99)
    env = TransformedEnv(make_env("CartPole-v1", 0), norm)
    td = env.rollout(3)
    assert torch.allclose(td["next", "reward"], torch.full((3, 1), 1.0 - 0.01))
    assert float(norm.scale) == 1.0 and bool(norm.seen)


@pytest.mark.parametrize("gamma", [1.0, -0.1, "0.9", True])
def test_bad_gamma(gamma):
    with pytest.raises(ValueError, match="gamma"):
        OptimisticRewardNormalization(gamma)


def test_nonfinite_reward_is_refused_and_state_kept():
    norm = OptimisticRewardNormalization(0.9)
    with pytest.raises(ValueError, match="non-finite"):
        norm.observe(torch.tensor([float("nan"), 2.0]))
    assert not bool(norm.seen) and float(norm.scale) == 1.0


def test_missing_reward_key():
    norm = OptimisticRewardNormalization(0.9)
    with pytest.raises(KeyError, match="reward"):
        norm(TensorDict({"next": {"r": torch.zeros(2, 1)}}, [2]))


def test_state_dict_round_trip():
    a = OptimisticRewardNormalization(0.9)
    a.observe(torch.tensor([-3.0]))
    b = OptimisticRewardNormalization(0.9)
    b.load_state_dict(a.state_dict())
    assert float(b.scale) == 3.0 and bool(b.seen)


# --------------------------------------------------------------------------------------
# TorchRL's transform test template: env checks, no env, compose, env, model, buffer,
# inverse; then the reward spec for leaf and Composite, Bounded and Unbounded specs.
# --------------------------------------------------------------------------------------
GAMMA = 0.9


def make_norm(out_keys=None):
    return OptimisticRewardNormalization(GAMMA, out_keys=out_keys)


def make_norm_new_key():
    return make_norm(out_keys=["norm_reward"])


def expected_norm(raw):
    """What the transform returns on a time-major stream ``raw`` ([T, ...]) seen in order."""
    flat = raw.reshape(raw.shape[0], -1)
    nonzero = flat.flatten().nonzero()
    scale = flat.flatten()[nonzero[0, 0]].abs() if nonzero.numel() else torch.tensor(1.0)
    return raw / scale + (GAMMA - 1)


def assert_normalised_per_copy(raw, out):
    """Copies along dim 0 (workers of a ParallelEnv) each keep a scale from the BridgeEnv rewards."""
    for r, o in zip(raw, out):
        zero = r == 0
        torch.testing.assert_close(o[zero], torch.full_like(o[zero], GAMMA - 1))
        scales = r[~zero] / (o[~zero] - (GAMMA - 1))
        if scales.numel():
            torch.testing.assert_close(scales, scales[:1].expand_as(scales))
            assert float(scales[0].abs()) in {10.0, 30.0, 40.0}


class TestOptimisticNormTemplate:
    @pytest.mark.parametrize("out_keys", [None, ["norm_reward"]])
    @pytest.mark.parametrize("bounded", [False, True])
    def test_single_trans_env_check(self, out_keys, bounded):
        env = envs.transformed(lambda: make_norm(out_keys), bounded=bounded)
        check_env_specs(env)
        out_key = "reward" if out_keys is None else "norm_reward"
        assert isinstance(env.full_reward_spec[out_key], Unbounded)
        if out_keys is not None:  # the raw reward keeps its own spec
            assert env.full_reward_spec["reward"] == envs.bridge(bounded).full_reward_spec["reward"]

    def test_serial_trans_env_check(self):
        env = envs.serial_of_transformed(make_norm_new_key, bounded=True)
        try:
            check_env_specs(env)
            assert isinstance(env.full_reward_spec["norm_reward"], Unbounded)
            assert env.full_reward_spec["norm_reward"].shape == (2, 1)
        finally:
            env.close()

    def test_parallel_trans_env_check(self):
        env = envs.parallel_of_transformed(make_norm_new_key, bounded=True)
        try:
            check_env_specs(env)
            torch.manual_seed(0)
            td = env.rollout(30, break_when_any_done=False)
            assert td["next", "reward"].ne(0).any()
            assert_normalised_per_copy(td["next", "reward"], td["next", "norm_reward"])
        finally:
            env.close()

    def test_trans_serial_env_check(self):
        norm = make_norm_new_key()
        env = envs.transformed_serial(norm, bounded=True)
        try:
            check_env_specs(env)  # its rollout already fixes the scale
            td = env.rollout(20, break_when_any_done=False)
            assert bool(norm.seen) and float(norm.scale) in {10.0, 30.0, 40.0}
            torch.testing.assert_close(
                td["next", "norm_reward"], td["next", "reward"] / norm.scale + (GAMMA - 1)
            )
        finally:
            env.close()

    def test_trans_parallel_env_check(self):
        env = envs.transformed_parallel(make_norm_new_key(), bounded=True)
        try:
            check_env_specs(env)
            torch.manual_seed(0)
            td = env.rollout(30, break_when_any_done=False)
            norm = env.transform
            torch.testing.assert_close(
                td["next", "norm_reward"], td["next", "reward"] / norm.scale + (GAMMA - 1)
            )
        finally:
            env.close()

    def test_transform_no_env(self):
        norm = make_norm()
        data = envs.transitions([0.0, 4.0, -2.0])
        norm.observe(data)
        out = norm(data)
        assert out is data
        torch.testing.assert_close(
            out["next", "reward"].squeeze(-1), torch.tensor([0.0, 1.0, -0.5]) + (GAMMA - 1)
        )
        # a "next"-prefixed key means the same entry; observe reads it too
        data = envs.transitions([8.0])
        norm = OptimisticRewardNormalization(GAMMA, in_keys=[("next", "reward")], out_keys=["n"])
        norm.observe(data)
        assert float(norm.scale) == 8.0
        out = norm(data)
        torch.testing.assert_close(out["next", "n"], torch.tensor([[1.0 + GAMMA - 1]]))
        assert torch.equal(out["next", "reward"], torch.tensor([[8.0]]))

    def test_transform_compose(self):
        from torchrl.envs import Compose

        norm = make_norm()
        norm.observe(torch.tensor([2.0]))
        t = Compose(RewardOffset(1.0, terminal="plain"), norm)  # (r - 1) / 2 + gamma - 1
        out = t(envs.transitions([1.0, 5.0]))
        torch.testing.assert_close(
            out["next", "reward"].squeeze(-1), torch.tensor([0.0, 2.0]) + (GAMMA - 1)
        )
        env = TransformedEnv(envs.bridge(), Compose(make_norm(), RewardSum()))
        check_env_specs(env)
        torch.manual_seed(0)
        td = env.rollout(30)
        torch.testing.assert_close(td["next", "episode_reward"][-1], td["next", "reward"].sum(0))

    def test_transform_env(self):
        norm = make_norm()
        raw, out = envs.paired_rollouts(norm)
        assert raw["next", "reward"].ne(0).any() and raw["next", "reward"].eq(0).any()
        torch.testing.assert_close(out["next", "reward"], expected_norm(raw["next", "reward"]))
        first = raw["next", "reward"][raw["next", "reward"] != 0][0]
        assert float(norm.scale) == float(first.abs())
        env = TransformedEnv(envs.bridge(), make_norm())
        assert "reward" not in env.reset()

    def test_transform_model(self):
        from tensordict.nn import TensorDictModule, TensorDictSequential

        norm = make_norm()
        norm.observe(torch.tensor([-4.0]))
        double = TensorDictModule(
            lambda r: 2 * r, in_keys=[("next", "reward")], out_keys=[("next", "doubled")]
        )
        out = TensorDictSequential(norm, double)(envs.transitions([4.0, 0.0]))
        torch.testing.assert_close(
            out["next", "doubled"].squeeze(-1), 2 * (torch.tensor([1.0, 0.0]) + (GAMMA - 1))
        )
        out = torch.nn.Sequential(norm, torch.nn.Identity())(envs.transitions([-8.0]))
        torch.testing.assert_close(out["next", "reward"], torch.tensor([[-2.0 + GAMMA - 1]]))

    @pytest.mark.parametrize("rbclass", [ReplayBuffer, TensorDictReplayBuffer])
    def test_transform_rb(self, rbclass):
        norm = make_norm_new_key()
        rb = rbclass(storage=LazyTensorStorage(10), batch_size=8)
        rb.append_transform(norm)
        data = envs.transitions(torch.arange(8.0))
        rb.extend(data)
        norm.observe(data)  # collection order: the first non-zero reward is 1
        sample = rb.sample()
        raw = rb.storage[torch.arange(8)]
        assert torch.equal(raw["next", "reward"], data["next", "reward"])
        assert "norm_reward" not in raw["next"]
        torch.testing.assert_close(
            sample["next", "norm_reward"], sample["next", "reward"] + (GAMMA - 1)
        )

    def test_transform_inverse(self):
        norm = make_norm()
        assert not norm.in_keys_inv
        data = envs.transitions([3.0, 0.0])
        assert torch.equal(norm.inv(data.clone())["next", "reward"], data["next", "reward"])
        rb = ReplayBuffer(storage=LazyTensorStorage(4), transform=norm)
        rb.extend(data)
        assert torch.equal(rb.storage[torch.arange(2)]["next", "reward"], data["next", "reward"])
        assert not bool(norm.seen)  # extend does not observe either


class TestOptimisticNormSpecs:
    @pytest.mark.parametrize("composite", [False, True])
    @pytest.mark.parametrize(
        "leaf",
        [
            Bounded(low=-1.0, high=2.0, shape=(1,)),
            Unbounded(shape=(1,)),
            Bounded(low=-1.0, high=2.0, shape=(1,), dtype=torch.float64),
        ],
        ids=["bounded", "unbounded", "bounded-f64"],
    )
    def test_reward_spec_becomes_unbounded(self, composite, leaf):
        spec = Composite(reward=leaf.clone()) if composite else leaf.clone()
        out = make_norm().transform_reward_spec(spec)
        out = out["reward"] if composite else out
        assert isinstance(out, Unbounded)
        assert out.shape == leaf.shape and out.dtype == leaf.dtype

    def test_integer_reward_spec_becomes_float(self):
        out = make_norm().transform_reward_spec(
            Bounded(low=-1, high=1, shape=(1,), dtype=torch.int64)
        )
        assert isinstance(out, Unbounded) and out.dtype == torch.get_default_dtype()

    def test_composite_new_key_registered_raw_kept(self):
        raw = Bounded(low=-1.0, high=1.0, shape=(1,))
        out = make_norm_new_key().transform_reward_spec(Composite(reward=raw.clone()))
        assert set(out.keys()) == {"reward", "norm_reward"}
        assert out["reward"] == raw and isinstance(out["norm_reward"], Unbounded)

    def test_missing_key_in_composite_is_named(self):
        with pytest.raises(KeyError, match="cost"):
            OptimisticRewardNormalization(GAMMA, in_keys=["cost"]).transform_reward_spec(
                Composite(reward=Unbounded(shape=(1,)))
            )

    def test_normalised_rewards_leave_any_fixed_bounds(self):
        # a small first non-zero reward scales the others up: [-10, 40] cannot be kept
        norm = make_norm()
        norm.observe(torch.tensor([0.01]))
        env = TransformedEnv(envs.bridge(bounded=True), norm)
        torch.manual_seed(0)
        td = env.rollout(40, break_when_any_done=False)
        assert float(td["next", "reward"].min()) < envs.REWARD_LOW
        assert env.full_reward_spec["reward"].is_in(td["next", "reward"])
        check_env_specs(env)
