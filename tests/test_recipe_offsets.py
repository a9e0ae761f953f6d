"""The recipe's offsets on n-step transitions, and the trigger window checked up front."""

import pytest
import torch

from torchrl_coin.cli import main
from torchrl_coin.training import DQNConfig, train_dqn


@pytest.mark.parametrize(
    "fields",
    [
        {"strategy": "dual-coin", "terminal": "plain"},
        {"strategy": "reward-shift"},
    ],
    ids=["dual-coin-plain", "reward-shift"],
)
@pytest.mark.slow
def test_plain_offset_on_n_step_rewards_follows_the_n_step_formula(fields):
    gamma, n = 0.9, 3
    cfg = DQNConfig(
        total_steps=400, learning_starts=100, hidden=(16,), seed=0, gamma=gamma, n_steps=n,
        **fields,
    )  # fmt: skip
    parts = {}
    res = train_dqn(cfg, on_start=parts.update)
    assert len(res.episode_returns) > 3  # it trained past the first samples
    offset, rb = parts["offset"], parts["replay_buffer"]
    assert offset.gamma == gamma and offset.terminal == "plain"

    def draw(b):  # the same indices each time (the uniform sampler draws from torch)
        offset.offset.fill_(b)
        torch.manual_seed(0)
        sample = rb.sample(256)
        return sample["steps_to_next_obs"].reshape(-1).double(), sample["next", "reward"]

    k, raw = draw(0.0)  # the n-step discounted sum of the env's rewards
    b = 0.7
    _, shifted = draw(b)
    raw, shifted = raw.reshape(-1).double(), shifted.reshape(-1).double()
    expected = raw - b * (1 - gamma**k) / (1 - gamma)
    assert n in set(k.long().tolist())  # n-step transitions were sampled
    assert torch.all(raw > 0)  # CartPole's +1 rewards, summed
    torch.testing.assert_close(shifted, expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("window", [1, 0])
def test_window_below_two_is_refused_by_the_config(window):
    with pytest.raises(ValueError, match="window"):
        DQNConfig(window=window).validate()


def test_cli_window_one_is_a_usage_error(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["train", "--window", "1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "window" in err and ">= 2" in err
    assert not out.exists()
