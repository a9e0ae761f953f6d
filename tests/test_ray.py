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

    from torchrl_coin.coin import ScheduleTrigger

    # the learner's updates reach the controller: once learning begins the start offset is
    # set from the data (CartPole's median reward, 1, above the 0.5 floor; eps_b = 0.1
    # until then), and the schedule's iterations add the reference bonus on top of it
    coin = run(
        400,
        workers=2,
        frames_per_batch=100,
        trigger=ScheduleTrigger(5),
        num_states=64,
        bonus_rule="reference",
    )
    assert coin.frames == 400
    assert coin.updates == 400  # one learner update per env step, each observed
    assert coin.episodes >= 5  # short random-ish CartPole episodes from both workers
    assert coin.initialised and coin.scale.start_offset_value == pytest.approx(1.0)
    assert coin.iterations >= 1 and coin.offset > 1.0


@pytest.mark.filterwarnings("ignore")
def test_ray_example_main_at_a_smoke_size(local_ray, capsys):
    from dqn_coin_ray import main

    main(["--total-steps", "200", "--workers", "1"])
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert out.startswith("episodes ") and out.endswith("offset 1.000")
