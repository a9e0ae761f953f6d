"""The write path of ``RewardOffset(terminal="capped", cap="median")`` keeps what the
reference functions compute: the sample, its count and the cap after every write, bit for
bit (signed zeros, non-finite rewards, writes that fill the sample, a loaded state), and
the sample-time shift agrees with the closed formula."""

from __future__ import annotations

import pytest
import torch

from torchrl_coin import RewardOffset
from torchrl_coin.transforms._step_cap import CAP_SAMPLE, sample_extend, sample_median

GAMMA = 0.97


def _bits(x: torch.Tensor) -> torch.Tensor:
    return x.contiguous().view(torch.int32) if x.dtype == torch.float32 else x


def _rewards(n: int, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    choices = torch.tensor([0.0, -0.0, 1.0, -1.0, 2.5, float("nan"), float("inf")])
    reward = choices[torch.randint(0, 7, (n,), generator=g)].reshape(n, 1)
    reward = reward + (torch.rand(n, 1, generator=g) < 0.3) * torch.randn(n, 1, generator=g)
    return reward, torch.rand(n, 1, generator=g) < 0.1


def test_every_write_matches_the_reference_sample_and_median():
    g = torch.Generator().manual_seed(0)
    t = RewardOffset(0.5, gamma=GAMMA)  # capped, median cap, ending floor
    sample, count = torch.zeros(CAP_SAMPLE), torch.tensor(0)
    cap, ending = torch.tensor(0.0), torch.tensor(0.0)
    sizes = [1] * 300 + [7, 3, 1, 40] * 20 + [128, 129, 4000, 5000, 1, 1]
    sizes += [100] * 60 + [8000, 1, 30] + [1] * 50  # a write of 100 fills the sample
    for i, n in enumerate(sizes):
        reward, terminated = _rewards(n, g)
        t.observe_rewards(reward, terminated)
        keep = ~terminated & torch.isfinite(reward)
        sample_extend(sample, count, reward, keep)
        median = sample_median(sample, count)
        cap = torch.where(torch.isnan(median), cap, median.clamp_min(0.0))
        ends = reward.masked_fill(~(terminated & torch.isfinite(reward)), -torch.inf).max()
        ending = torch.maximum(ending, ends)
        assert torch.equal(t.cap_sample_count, count), i
        assert torch.equal(_bits(t.cap_sample), _bits(sample)), i
        assert torch.equal(_bits(t.step_reward_cap), _bits(cap)), i
        assert torch.equal(_bits(t.ending_reward_max), _bits(ending)), i
        if i == 350:  # a load in the middle: the sample's copy is made again
            t.load_state_dict({k: v.clone() for k, v in t.state_dict().items()})
    assert int(count) == CAP_SAMPLE


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_small_cpu_writes_read_on_the_host_match_the_tensor_ops(dtype):
    g = torch.Generator().manual_seed(1)
    on_host, by_tensors = RewardOffset(0.5, gamma=GAMMA), RewardOffset(0.5, gamma=GAMMA)
    for i, n in enumerate([1, 2, 5, 64, 128, 1, 3] * 12):
        reward, terminated = _rewards(n, g)
        reward = reward.to(dtype) * 1.1  # rounded again where the sample keeps float32
        on_host.observe_rewards(reward, terminated)
        by_tensors._observe_tensors(reward, terminated)
        for name, held in by_tensors.state_dict().items():
            assert torch.equal(_bits(on_host.state_dict()[name]), _bits(held)), (i, name)
    assert on_host._fill.host is not None  # the host path ran


def test_the_sample_time_shift_is_the_formula():
    t = RewardOffset(0.75, gamma=GAMMA)
    t.observe_rewards(torch.tensor([[0.25], [2.0], [3.0]]), torch.tensor([[0], [0], [1]]).bool())
    reward = torch.randn(64, 1)
    terminated = torch.rand(64, 1) < 0.3
    charge = torch.minimum(t.offset, t.step_reward_cap) / (1 - GAMMA)
    charge = torch.minimum(t.offset / (1 - GAMMA), torch.maximum(charge, t.ending_reward_max))
    expected = reward - t.offset + torch.where(terminated, GAMMA * -charge, torch.zeros(()))
    assert torch.equal(t.shift(reward, terminated), expected)
    t.offset.add_(1.0)  # a raised offset is seen by the next shift
    charge = torch.minimum(t.offset, t.step_reward_cap) / (1 - GAMMA)
    charge = torch.minimum(t.offset / (1 - GAMMA), torch.maximum(charge, t.ending_reward_max))
    expected = reward - t.offset + torch.where(terminated, GAMMA * -charge, torch.zeros(()))
    assert torch.equal(t.shift(reward, terminated), expected)
