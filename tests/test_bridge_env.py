"""Tests of BridgeEnv: dynamics and rewards cell by cell, slips, seeds, specs, batching."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_coin.envs import DOWN, LEFT, RIGHT, UP, BridgeEnv
from torchrl_coin.envs.bridge import layout_kinds, start_column

H7_STATIONARY = ["HHHHHHH", "gFSFFFG", "HHHHHHH", "HHHHHHH"]
H7_CHANGED = ["HHHHHHH", "gFSFFFG", "HHHHFHH", "HHHHFFB"]
CHAR_REWARD = {"H": -10.0, "g": 10.0, "G": 30.0, "B": 40.0}
MOVES = {UP: (-1, 0), DOWN: (1, 0), LEFT: (0, -1), RIGHT: (0, 1)}


def _place(env: BridgeEnv, cells: list[int]) -> None:
    """Puts the copies of ``env`` on the given cells (test helper)."""
    env._dynamics.state.cell = torch.tensor(cells, dtype=torch.long)


def _expected(grid: list[str], r: int, c: int, a: int) -> tuple[int, int, float, bool]:
    dr, dc = MOVES[a]
    r2, c2 = r + dr, c + dc
    if not (0 <= r2 < len(grid) and 0 <= c2 < len(grid[0])):
        r2, c2 = r, c
    ch = grid[r2][c2]
    return r2, c2, CHAR_REWARD.get(ch, 0.0), ch in CHAR_REWARD


def test_action_constants_order():
    assert (UP, DOWN, LEFT, RIGHT) == (0, 1, 2, 3)


@pytest.mark.parametrize("H,col", [(5, 1), (7, 2), (15, 6), (31, 14)])
def test_start_column(H, col):
    env = BridgeEnv(H, seed=0)
    td = env.reset()
    assert start_column(H) == col
    assert int(td["state"]) == H + col
    assert td["observation"].argmax().item() == H + col
    assert td["observation"].sum().item() == 1.0


@pytest.mark.parametrize("changed,grid", [(False, H7_STATIONARY), (True, H7_CHANGED)])
def test_layout_h7_matches_reference(changed, grid):
    env = BridgeEnv(7, nonstationary=changed, seed=0)
    env.reset()
    _place(env, [0])  # agent off the picture: a hole cell, rendered as "A" at (0, 0)
    picture = env.render().splitlines()
    expected = [row.replace("S", "F") for row in grid]
    expected[1] = expected[1][:2] + "S" + expected[1][3:]
    assert picture[1:] == expected[1:]
    assert picture[0] == "A" + expected[0][1:]
    chars = {0: "H", 1: "F", 2: "g", 3: "G", 4: "B"}
    kinds = layout_kinds(7, changed)
    assert ["".join(chars[k] for k in row) for row in kinds] == [
        row.replace("S", "F") for row in grid
    ]


@pytest.mark.parametrize("changed,grid", [(False, H7_STATIONARY), (True, H7_CHANGED)])
def test_dynamics_cell_by_cell_h7(changed, grid):
    """Every non-terminal cell x every action: next cell, reward, termination."""
    H = 7
    floor = [(r, c) for r in range(4) for c in range(H) if grid[r][c] in "FS"]  # non-terminal cells
    pairs = [(r, c, a) for (r, c) in floor for a in range(4)]
    env = BridgeEnv(H, nonstationary=changed, batch_size=len(pairs), seed=0)
    env.reset()
    _place(env, [r * H + c for r, c, _ in pairs])
    td = env.reset().clone()
    _place(env, [r * H + c for r, c, _ in pairs])
    td["action"] = torch.tensor([a for _, _, a in pairs])
    out = env.step(td)["next"]
    for i, (r, c, a) in enumerate(pairs):
        r2, c2, rew, term = _expected(grid, r, c, a)
        assert int(out["state"][i]) == r2 * H + c2, (r, c, a)
        assert float(out["reward"][i, 0]) == rew, (r, c, a)
        assert bool(out["terminated"][i, 0]) == term, (r, c, a)
        assert bool(out["done"][i, 0]) == term
        assert float(out["observation"][i, r2 * H + c2]) == 1.0


def test_walls_and_step_reward():
    env = BridgeEnv(7, nonstationary=True, step_reward=-1.0, batch_size=2, seed=0)
    env.reset()
    _place(env, [3 * 7 + 4, 3 * 7 + 5])  # bottom row path cells
    state, reward, term = env.step_tensors(torch.tensor([DOWN, RIGHT]))
    assert state.tolist() == [3 * 7 + 4, 3 * 7 + 6]  # wall: stays; right: the +40 goal
    assert reward.tolist() == [-1.0, 40.0]
    assert term.tolist() == [False, True]


def test_optimal_paths_returns():
    """Greedy walks: right to +30 (stationary), the new path to +40 (changed)."""
    env = BridgeEnv(15, seed=0)
    env.reset()
    total, steps = 0.0, 0
    while True:
        _, r, t = env.step_tensors(torch.tensor(RIGHT))
        total, steps = total + float(r), steps + 1
        if t:
            break
    assert (total, steps) == (30.0, 8)
    env = BridgeEnv(7, nonstationary=True, seed=0)
    env.reset()
    rewards = [float(env.step_tensors(torch.tensor(a))[1]) for a in (RIGHT, RIGHT, DOWN, DOWN)]
    _, r, t = env.step_tensors(torch.tensor(RIGHT))
    _, r, t = env.step_tensors(torch.tensor(RIGHT))
    assert rewards == [0.0] * 4 and float(r) == 40.0 and bool(t)


def test_stationary_layout_has_unreachable_row3():
    """In the stationary layout rows 2-3 are holes: a step down from the bridge falls."""
    env = BridgeEnv(7, batch_size=7, seed=0)
    env.reset()
    _place(env, [7 + c for c in range(7)])
    state, reward, term = env.step_tensors(torch.full((7,), DOWN))
    # the two goal cells are absorbing (reward 0); every bridge floor cell falls into row 2
    assert state.tolist() == [7, 15, 16, 17, 18, 19, 13]
    assert reward.tolist() == [0.0, -10, -10, -10, -10, -10, 0.0]
    assert term.all()


def test_slip_rate_and_uniform_other_action():
    n = 20000
    env = BridgeEnv(15, slip_prob=0.3, batch_size=n, seed=123)
    env.reset()
    state, _, _ = env.step_tensors(torch.full((n,), RIGHT))
    start = env.start_state
    moved = {
        "right": (state == start + 1).float().mean().item(),
        "left": (state == start - 1).float().mean().item(),
        "up": (state == start - 15).float().mean().item(),
        "down": (state == start + 15).float().mean().item(),
    }
    # binomial std for p = 0.7, n = 20000: 0.0032; for 0.1: 0.0021. Use 4 sigma.
    assert abs(moved["right"] - 0.7) < 0.013
    for k in ("left", "up", "down"):
        assert abs(moved[k] - 0.1) < 0.0085, moved


def test_per_copy_slip_prob():
    n = 4000
    env = BridgeEnv(15, slip_prob=torch.tensor([0.0, 0.5]).repeat(n), batch_size=2 * n, seed=1)
    env.reset()
    state, _, _ = env.step_tensors(torch.full((2 * n,), RIGHT))
    moved = (state != env.start_state + 1).reshape(n, 2).float().mean(0)
    assert moved[0].item() == 0.0 and abs(moved[1].item() - 0.5) < 0.04
    with pytest.raises(ValueError, match="per-copy slip_prob"):
        BridgeEnv(7, slip_prob=torch.tensor([0.1, 0.2]), batch_size=3)


def test_no_slip_when_deterministic():
    env = BridgeEnv(15, batch_size=1000, seed=0)
    env.reset()
    state, _, _ = env.step_tensors(torch.full((1000,), LEFT))
    assert (state == env.start_state - 1).all()


def test_copy_stream_independent_of_batch_size_and_seeded():
    actions = torch.tensor([RIGHT, LEFT, RIGHT, LEFT, RIGHT, RIGHT])

    def run(batch, seed):
        env = BridgeEnv(15, slip_prob=0.5, batch_size=batch, seed=seed)
        env.reset()
        traj = []
        for t in range(40):
            s, _, d = env.step_tensors(actions[t % 6].expand(batch))
            traj.append(s.clone())
            env.reset_tensors(d)
        return torch.stack(traj, -1)

    small, big = run(2, 7), run(5, 7)
    assert torch.equal(small, big[:2])
    assert torch.equal(run(3, 7), run(3, 7))
    assert not torch.equal(run(3, 8), run(3, 7))


def test_copies_statistically_independent():
    """Slip indicators of copy 0 and copy 1 are uncorrelated over many steps."""
    env = BridgeEnv(15, slip_prob=0.5, batch_size=2, seed=3)
    env.reset()
    slips = []
    for _ in range(4000):
        s, _, _d = env.step_tensors(torch.tensor([RIGHT, RIGHT]))
        slips.append(s != env.start_state + 1)
        env.reset_tensors(torch.ones(2, dtype=torch.bool))
    x = torch.stack(slips).float()
    corr = torch.corrcoef(x.T)[0, 1].item()
    assert abs(corr) < 4 / math.sqrt(4000)
    assert abs(x.mean().item() - 0.5) < 0.03


@pytest.mark.parametrize("batch_size", [None, 4, (2, 3)])
def test_check_env_specs_and_rollout(batch_size):
    env = BridgeEnv(7, slip_prob=0.1, batch_size=batch_size, seed=0)
    check_env_specs(env)
    tenv = TransformedEnv(env, StepCounter(12))
    check_env_specs(tenv)
    roll = tenv.rollout(30, break_when_any_done=False)
    bs = env.batch_size
    assert roll.batch_size == torch.Size([*bs, 30])
    assert roll["next", "reward"].shape == torch.Size([*bs, 30, 1])
    assert roll["state"].shape == torch.Size([*bs, 30])
    assert roll["observation"].shape == torch.Size([*bs, 30, 28])
    # rewards are only the bridge's values
    vals = set(roll["next", "reward"].unique().tolist())
    assert vals <= {0.0, -10.0, 10.0, 30.0}
    # done is terminated or truncated (StepCounter at 12)
    nxt = roll["next"]
    assert torch.equal(nxt["done"], nxt["terminated"] | nxt["truncated"])


def test_episode_counting_and_switch_at_episode():
    env = BridgeEnv(7, batch_size=2, switch_at_episode=2, seed=0)
    env.reset()
    for _ in range(3):  # copy 0 falls each episode; copy 1 walks left and stays on the bridge
        _s, _, _d = env.step_tensors(torch.tensor([UP, LEFT]))
        assert env.layout_changed.tolist() == [env.episodes[0].item() >= 2, False]
        env.reset_tensors(torch.tensor([True, False]))
    assert env.episodes.tolist() == [3, 0]
    assert env.layout_changed.tolist() == [True, False]
    # copy 1 has walked into the +10 goal (start column 2, two lefts)
    assert int(env._dynamics.state.cell[1]) == 7


def test_switch_layout_on_demand_and_nonstationary_from_start():
    env = BridgeEnv(7, batch_size=2, seed=0)
    env.reset()
    env.step_tensors(torch.tensor([RIGHT, RIGHT]))
    env.switch_layout()
    s, r, t = env.step_tensors(torch.tensor([RIGHT, DOWN]))  # col 4; copy 1 from col 3 falls
    assert env.layout_changed.all()
    assert t.tolist() == [False, True]
    s, r, t = env.step_tensors(torch.tensor([DOWN, UP]))
    assert int(s[0]) == 2 * 7 + 4 and float(r[0]) == 0.0 and not bool(t[0])
    env2 = BridgeEnv(7, nonstationary=True, seed=0)
    assert bool(env2.reset() is not None) and env2.layout_changed.item()


def test_generic_changed_layout_h15():
    grid = layout_kinds(15, True)
    assert grid[2][12] == 1 and grid[3][12] == 1 and grid[3][13] == 1 and grid[3][14] == 4
    assert sum(k == 1 for k in grid[2]) == 1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"H": 6},
        {"H": 3},
        {"H": 7.0},
        {"H": 7, "slip_prob": 1.5},
        {"H": 7, "slip_prob": -0.1},
        {"H": 7, "step_reward": float("nan")},
        {"H": 7, "switch_at_episode": -1},
        {"H": 7, "batch_size": 0},
    ],
)
def test_bad_params(kwargs):
    with pytest.raises(ValueError, match="BridgeEnv"):
        BridgeEnv(**kwargs)


def test_bad_actions():
    env = BridgeEnv(7, batch_size=2, seed=0)
    td = env.reset()
    td["action"] = torch.tensor([0, 4])
    with pytest.raises(ValueError, match=r"0\.\.3.*got 4 for copy 1"):
        env.step(td)
    with pytest.raises(ValueError, match="got -1"):
        env.step_tensors(torch.tensor([-1, 0]))
    with pytest.raises(ValueError, match="integers"):
        env.step_tensors(torch.tensor([0.0, 1.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step_tensors(torch.tensor([0, 1, 2]))


def test_render_shows_agent():
    env = BridgeEnv(7, seed=0)
    env.reset()
    assert env.render().splitlines()[1] == "gFAFFFG"
    env.step_tensors(torch.tensor(RIGHT))
    assert env.render().splitlines()[1] == "gFSAFFG"
    with pytest.raises(ValueError, match="copy"):
        env.render(3)
