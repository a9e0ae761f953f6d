"""DualCOIN with TorchRL's multi-process collectors: the offset lives on the learner side,
so COIN sees the same episodes whatever collected them."""

import pytest
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import DispersionTrigger


def make_env():
    return TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))


class EpisodeSums:
    """Per-trajectory reward sums by hand, across batches, keyed by (worker, trajectory id)."""

    def __init__(self):
        self.running = {}
        self.finished = []

    def add(self, batch):
        rows = batch if batch.ndim == 2 else batch.unsqueeze(0)  # [workers, time]
        for w in range(rows.shape[0]):
            row = rows[w]
            ids = row["collector", "traj_ids"].reshape(-1).tolist()
            rewards = row["next", "reward"].reshape(-1).tolist()
            dones = row["next", "done"].reshape(-1).tolist()
            for tid, r, d in zip(ids, rewards, dones):
                key = (w, tid)
                self.running[key] = self.running.get(key, 0.0) + r
                if d:
                    self.finished.append(self.running.pop(key))


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("multi", [False, True])
def test_coin_sees_every_episode_of_the_collector(multi):
    kwargs = dict(frames_per_batch=200, total_frames=400, auto_register_policy_transforms=False)
    if multi:
        collector = MultiSyncCollector([make_env, make_env], policy=None, **kwargs)
    else:
        collector = Collector(make_env(), policy=None, **kwargs)
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.99,
        bonus_rule=0.3,
        trigger=DispersionTrigger(window=5, min_episodes_between=5, threshold=10.0),
        start=None,
    )
    sums = EpisodeSums()
    try:
        for batch in collector:
            coin.observe(batch)
            sums.add(batch)
            coin.step()
    finally:
        collector.shutdown()
    assert coin.frames == 400
    by_hand = sums.finished
    assert coin.episodes == len(by_hand) > 5  # random CartPole episodes are short
    # the window holds the last returns, equal to the per-trajectory sums
    assert list(coin.trigger._returns) == pytest.approx(by_hand[-len(coin.trigger._returns) :])
    assert coin.iterations >= 1  # threshold 10: every full window fires
