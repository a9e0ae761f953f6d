"""StepSwitchBridgeEnv: the bridge whose layout changes after a number of env steps."""

import pytest
import torch
from torchrl.envs import RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_coin.envs import DOWN, LEFT, RIGHT, UP, BridgeEnv, StepSwitchBridgeEnv

# from the start (row 1, column 2): to column 4, down twice, right twice: the +40 goal
NEW_GOAL_PATH = [RIGHT, RIGHT, DOWN, DOWN, RIGHT, RIGHT]
OLD_GOAL_PATH = [RIGHT, RIGHT, RIGHT, RIGHT]


def _run(env, actions):
    """Steps one unbatched copy from a reset; returns (rewards, terminated flags, states)."""
    td = env.reset()
    rewards, terms, states = [], [], []
    for a in actions:
        td["action"] = torch.tensor(a)
        nxt = env.step(td)["next"]
        rewards.append(float(nxt["reward"]))
        terms.append(bool(nxt["terminated"]))
        states.append(int(nxt["state"]))
        td = nxt
    return rewards, terms, states


def test_specs():
    check_env_specs(StepSwitchBridgeEnv(switch_at_step=3, seed=0))
    check_env_specs(StepSwitchBridgeEnv(switch_at_step=3, batch_size=4, seed=0))
    env = TransformedEnv(
        StepSwitchBridgeEnv(switch_at_step=5, seed=0), StepCounter(20)
    ).append_transform(RewardSum())
    check_env_specs(env)


def test_switch_happens_at_the_given_step():
    env = StepSwitchBridgeEnv(switch_at_step=7, seed=0)
    env.reset()
    td = env.reset()
    for i in range(10):
        assert env.steps_taken == i
        assert env.switched == (i >= 7)
        assert bool(env.layout_changed) == (i >= 7)
        td["action"] = torch.tensor(LEFT if i % 2 else RIGHT)  # stay on the bridge
        td = env.step(td)["next"]
    assert env.steps_taken == 10


def test_down_at_column_4_is_a_fall_before_and_the_path_after():
    H = 7
    env = StepSwitchBridgeEnv(H, switch_at_step=3, seed=0)
    # steps 0..2, stationary: down from column 4 is a fall
    rewards, terms, _ = _run(env, [RIGHT, RIGHT, DOWN])
    assert rewards == [0.0, 0.0, -10.0] and terms == [False, False, True]
    assert env.switched
    # steps 3..8, changed layout: the new path leads to +40
    rewards, terms, states = _run(env, NEW_GOAL_PATH)
    assert rewards == [0.0] * 5 + [40.0]
    assert terms == [False] * 5 + [True]
    assert states[-1] == env.cell(3, H - 1)
    # the old goal still pays +30, the hole beside the path still -10
    assert _run(env, OLD_GOAL_PATH)[0] == [0.0, 0.0, 0.0, 30.0]
    assert _run(env, [RIGHT, RIGHT, DOWN, RIGHT])[0] == [0.0, 0.0, 0.0, -10.0]
    # undiscounted return of the new path with step_reward 0: 40
    assert sum(_run(env, NEW_GOAL_PATH)[0]) == 40.0


def test_switch_mid_episode_continues_on_the_bridge():
    env = StepSwitchBridgeEnv(switch_at_step=2, seed=0)
    rewards, terms, _ = _run(env, NEW_GOAL_PATH)  # switch after the two RIGHTs
    assert rewards[-1] == 40.0 and terms == [False] * 5 + [True]


def test_matches_bridge_env_layouts():
    pre = StepSwitchBridgeEnv(switch_at_step=100, seed=0)
    post = StepSwitchBridgeEnv(switch_at_step=0, seed=0)
    assert pre.render() == BridgeEnv(7, seed=0).render()
    assert post.render() == BridgeEnv(7, nonstationary=True, seed=0).render()
    assert post.switched and bool(post.layout_changed)


def test_batched_copies_switch_together():
    env = StepSwitchBridgeEnv(switch_at_step=2, batch_size=3, seed=0)
    td = env.reset()
    for _ in range(2):
        td["action"] = torch.full((3,), UP)  # every copy falls and is reset
        td = env.step_and_maybe_reset(td)[1]
    assert bool(env.layout_changed.all())
    assert env.steps_taken == 2


def test_seeded_reproducibility_with_slips():
    def trajectory(seed):
        env = StepSwitchBridgeEnv(switch_at_step=50, slip_prob=0.3, batch_size=4, seed=seed)
        td = env.reset()
        out = []
        gen = torch.Generator().manual_seed(123)
        for _ in range(120):
            td["action"] = torch.randint(4, (4,), generator=gen)
            nxt, td = env.step_and_maybe_reset(td)
            out.append(torch.cat([nxt["next", "state"].float(), nxt["next", "reward"][..., 0]]))
        return torch.stack(out)

    a, b, c = trajectory(3), trajectory(3), trajectory(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(switch_at_step=-1),
        dict(switch_at_step=1.5),
        dict(switch_at_step=True),
        dict(switch_at_step=3, switch_at_episode=2),
        dict(switch_at_step=3, nonstationary=True),
    ],
)
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError, match="StepSwitchBridgeEnv"):
        StepSwitchBridgeEnv(**kwargs)
