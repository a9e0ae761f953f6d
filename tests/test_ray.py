"""Dual-COIN with TorchRL's Ray-based collector, on a local Ray instance started by the test."""

import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # a local Ray instance: tens of seconds

ray = pytest.importorskip("ray", reason="ray is not installed: pip install 'torchrl-coin[ray]'")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    yield
    ray.shutdown()


@pytest.mark.filterwarnings("ignore")
def test_dual_coin_with_ray_collector(local_ray):
    from dqn_coin_ray import run

    from torchrl_coin import ScheduleTrigger

    # the schedule fires before any learner update: the offset starts at eps_b and each
    # iteration adds the reference bonus (the default start waits for learning)
    coin = run(
        400,
        workers=2,
        frames_per_batch=100,
        trigger=ScheduleTrigger(5),
        num_states=64,
        initial_fraction=None,
        bonus_rule="reference",
    )
    assert coin.frames == 400
    assert coin.episodes >= 5  # short random-ish CartPole episodes from both workers
    assert coin.iterations >= 1 and coin.offset > 0.1
