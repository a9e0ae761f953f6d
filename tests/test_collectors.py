"""DualCOIN with TorchRL's multi-process collectors: the offset lives on the learner side,
so COIN sees the same episodes whatever collected them."""

import pytest
import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv

from torchrl_coin import DualCOIN, RewardOffset


def make_env():
    return TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))


def episode_returns_by_hand(batch):
    """Per-trajectory reward sums, from the collector's trajectory ids."""
    flat = batch.reshape(-1)
    done = flat["next", "done"].reshape(-1)
    ids = flat["collector", "traj_ids"].reshape(-1)
    rewards = flat["next", "reward"].reshape(-1)
    out = []
    for i in done.nonzero().reshape(-1).tolist():
        out.append(float(rewards[(ids == ids[i]) & (torch.arange(len(ids)) <= i)].sum()))
    return out


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("multi", [False, True])
def test_coin_sees_every_episode_of_the_collector(multi):
    kwargs = dict(frames_per_batch=200, total_frames=400, auto_register_policy_transforms=False)
    if multi:
        collector = MultiSyncCollector([make_env, make_env], policy=None, **kwargs)
    else:
        collector = Collector(make_env(), policy=None, **kwargs)
    coin = DualCOIN(
        RewardOffset(),
        None,
        None,
        gamma=0.99,
        horizon=500,
        bonus_rule=0.3,
        window=5,
        min_episodes_between=5,
        dispersion_threshold=10.0,
    )
    by_hand = []
    try:
        for batch in collector:
            coin.observe(batch)
            by_hand.extend(episode_returns_by_hand(batch))
            coin.step()
    finally:
        collector.shutdown()
    assert coin.frames == 400
    assert coin.episodes == len(by_hand) > 5  # random CartPole episodes are short
    # the window holds the last returns, equal to the per-trajectory sums
    assert list(coin.trigger._returns) == pytest.approx(by_hand[-len(coin.trigger._returns) :])
    assert coin.iterations >= 1  # threshold 10: every full window fires
