"""The median start (``start_basis="median"``) and the start-relative bonus (``"start"``).

A start sized by the *largest* per-step reward follows the rarest step: on a lander whose
legs touch down once per episode (about +100) while the typical step pays below 0, it
sets an offset of 100 per step. The median follows the typical step.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import RewardScale, ScaledStart, ScheduleTrigger, StartBonus
from torchrl_coin.coin.bonus import make_bonus_rule
from torchrl_coin.coin.scale import MEDIAN_SAMPLE
from torchrl_coin.training import DQNConfig

GAMMA = 0.99
#: a lander-like stream: mostly small negative steps, one touch-down of +100 (not terminal),
#: a crash of -100 (terminal)
LANDER = ([-1.5, -0.3, 0.4, -2.0, 100.0, -0.8, -100.0], [False] * 6 + [True])
#: a CartPole-like stream: +1 on every step, the fall is terminal
POLE = ([1.0] * 6, [False] * 5 + [True])
#: a MiniGrid-like stream: 0 per step, the goal (terminal) pays 0.9
GOAL = ([0.0] * 5 + [0.9], [False] * 5 + [True])


def _batch(rewards, terminated) -> TensorDict:
    n = len(rewards)
    return TensorDict(
        {
            "observation": torch.randn(n, 3),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,)), 2),
            "next": {
                "observation": torch.randn(n, 3),
                "reward": torch.tensor(rewards, dtype=torch.float32).reshape(n, 1),
                "done": torch.tensor(terminated).reshape(n, 1),
                "terminated": torch.tensor(terminated).reshape(n, 1),
                "episode_reward": torch.zeros(n, 1),
            },
        },
        batch_size=[n],
    )


def _coin(
    terminal: str = "capped", basis: str | None = "median", floor: float | None = None, **kwargs
) -> DualCOIN:
    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    extra = {"cap": "largest", "ending_floor": False} if terminal == "capped" else {}
    offset = RewardOffset(terminal=terminal, gamma=GAMMA, **extra)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=4, transform=offset)
    kwargs.setdefault("bonus_rule", "start")
    # the mechanisms without the default's floor
    start = ScaledStart(fraction=1.0, basis=basis, floor=floor)
    return DualCOIN.from_loss(loss, rb, start=start, **kwargs)


def _start(coin: DualCOIN, stream) -> DualCOIN:
    """One collected batch, one learner update, one step: where the scaled start is set."""
    coin.observe(_batch(*stream))
    coin.replay_buffer.extend(_batch(*stream))
    coin.observe_loss()
    coin.step()
    return coin


# ------------------------------------------------------------------ the scale
def test_median_reads_non_terminal_rewards_only_and_keeps_the_first_ones():
    scale = RewardScale(sample_size=5)
    assert scale.median_nonterminal_reward is None
    scale.observe(rewards=torch.tensor(LANDER[0]), terminated=torch.tensor(LANDER[1]))
    assert scale.nonterminal_sample == pytest.approx([-1.5, -0.3, 0.4, -2.0, 100.0])
    assert scale.median_nonterminal_reward == pytest.approx(-0.3)
    assert scale.max_nonterminal_reward == pytest.approx(100.0)  # the max follows the rare step
    scale.observe(rewards=torch.tensor([5.0, 5.0]), terminated=torch.tensor([False, False]))
    assert len(scale.nonterminal_sample) == 5  # full: later steps do not enter
    nan = RewardScale(sample_size=5)
    nan.observe(
        rewards=torch.tensor([float("nan"), 2.0, float("inf")]),
        terminated=torch.tensor([False, False, False]),
    )
    assert nan.nonterminal_sample == [2.0]
    assert RewardScale().nonterminal_sample == []  # sample_size=0 keeps nothing


def test_median_start_offsets_on_the_three_kinds_of_task():
    """``B0 = fraction * median r_nt``; ``None`` (the offset stays) where the median step
    pays 0 or less."""
    for (rewards, terminated), expected in ((POLE, 1.0), (GOAL, None), (LANDER, None)):
        scale = RewardScale(sample_size=MEDIAN_SAMPLE)
        scale.observe(rewards=torch.tensor(rewards), terminated=torch.tensor(terminated))
        ready, b0 = scale.start_offset(GAMMA, 1.0, "median")
        assert ready
        assert b0 == (pytest.approx(expected) if expected is not None else None)
    scale = RewardScale(sample_size=10)
    scale.observe(rewards=torch.tensor([2.0, 4.0, 6.0]), terminated=torch.zeros(3, dtype=bool))
    assert scale.start_offset(GAMMA, 0.5, "median") == (True, pytest.approx(2.0))


def test_scale_state_round_trip_keeps_the_sample_and_rejects_bad_entries():
    scale = RewardScale(sample_size=4)
    scale.observe(rewards=torch.tensor(POLE[0]), terminated=torch.tensor(POLE[1]))
    scale.start_offset_value = 1.0
    restored = RewardScale(sample_size=4)
    restored.load_state_dict(scale.state_dict())
    assert restored.nonterminal_sample == scale.nonterminal_sample
    assert restored.start_offset_value == 1.0
    old = {"max_abs_reward": 1.0}  # a state from before the sample existed
    legacy = RewardScale(sample_size=4)
    legacy.load_state_dict(old)
    assert legacy.nonterminal_sample == [] and legacy.start_offset_value == 0.0
    bad = dict(scale.state_dict(), nonterminal_sample=[1.0, float("nan")])
    with pytest.raises(ValueError, match="nonterminal_sample"):
        restored.load_state_dict(bad)
    assert restored.nonterminal_sample == [1.0, 1.0, 1.0, 1.0]  # unchanged
    with pytest.raises(ValueError, match="start_offset_value"):
        restored.load_state_dict(dict(scale.state_dict(), start_offset_value=-1.0))
    with pytest.raises(ValueError, match="sample_size"):
        RewardScale(sample_size=-1)


# ------------------------------------------------------------------ the bonus
def test_start_bonus_is_a_share_of_the_start_offset():
    scale = RewardScale()
    rule = StartBonus(scale, fraction=0.5)
    assert rule(None) is None
    scale.start_offset_value = 0.1
    assert rule(None) == pytest.approx(0.05)
    assert isinstance(
        make_bonus_rule("start", gamma=GAMMA, horizon=None, eps_b=0.1, scale=scale), StartBonus
    )
    with pytest.raises(ValueError, match="RewardScale"):  # unbound: DualCOIN binds its own
        make_bonus_rule("start", gamma=GAMMA, horizon=None, eps_b=0.1)(None)
    with pytest.raises(ValueError, match="fraction"):
        StartBonus(scale, fraction=-0.5)


# ------------------------------------------------------------------ in DualCOIN
def test_dual_coin_median_start_follows_the_typical_step():
    """CartPole-like: B0 = 1 (every non-terminal shifted reward at most 0, as the largest-
    reward start gives). Lander-like: the median step pays below 0, so the offset stays at
    ``eps_b`` where the largest-reward start sets 100. Sparse goal: ``eps_b`` stays."""
    torch.manual_seed(0)
    pole = _start(_coin(basis="median"), POLE)
    assert pole.offset == pytest.approx(1.0) and pole.scale.start_offset_value == pytest.approx(1.0)
    lander = _start(_coin(basis="median"), LANDER)
    assert lander.initialised and lander.offset == pytest.approx(0.1)
    assert lander.scale.start_offset_value == pytest.approx(0.1)
    largest = _start(_coin(basis="nonterminal"), LANDER)
    assert largest.offset == pytest.approx(100.0)
    goal = _start(_coin(basis="median"), GOAL)
    assert goal.offset == pytest.approx(0.1)
    # the capped terminal value of the lander: the closed form at B = 0.1 (c = 100 from
    # the touch-down), so the crash bootstraps from -B / (1 - gamma) = -10
    shifted = lander.reward_offset(_batch(*LANDER))["next", "reward"].reshape(-1)
    closed_form = -100.0 - 0.1 + GAMMA * (-0.1 / (1 - GAMMA))
    assert shifted[-1].item() == pytest.approx(closed_form, rel=1e-5)
    assert shifted[4].item() == pytest.approx(100.0 - 0.1, rel=1e-5)


def test_dual_coin_start_bonus_adds_half_the_start_per_iteration():
    torch.manual_seed(0)
    coin = _start(_coin(basis="median", trigger=ScheduleTrigger(1, unit="steps")), POLE)
    assert coin.offset == pytest.approx(1.0)
    coin.observe(_batch(*POLE))
    assert coin.step() == pytest.approx(0.5)
    assert coin.offset == pytest.approx(1.5)
    assert coin.scale.start_offset_value == pytest.approx(1.0)  # the start, not the offset


def test_dual_coin_checkpoint_before_the_start_restores_the_same_start():
    torch.manual_seed(0)
    coin = _coin(basis="median")
    coin.observe(_batch(*POLE))
    state = coin.state_dict()
    resumed = _coin(basis="median")
    resumed.load_state_dict(state)
    assert resumed.scale.nonterminal_sample == coin.scale.nonterminal_sample
    resumed.replay_buffer.extend(_batch(*POLE))
    resumed.observe_loss()
    resumed.step()
    assert resumed.offset == pytest.approx(1.0)


def test_config_accepts_the_median_start_and_the_start_bonus():
    DQNConfig(strategy="dual-coin", start_basis="median", bonus_rule="start").validate()
    with pytest.raises(ValueError, match="bonus_rule"):
        DQNConfig(bonus_rule="starts").validate()
    with pytest.raises(ValueError, match="median"):
        _coin(basis="medians")


# ------------------------------------------------- the capped value's median cap
def _shift(offset: RewardOffset, rewards, terminated) -> torch.Tensor:
    batch = _batch(rewards, terminated)
    offset.inv(batch)  # written to the buffer: the cap reads the rewards there
    return offset(batch)["next", "reward"].reshape(-1)


def test_median_cap_is_the_plain_offset_where_the_typical_step_pays_nothing():
    """A lander-like stream: the largest per-step reward (100, the touch-down) makes the
    capped value the closed form, the median (below 0) the plain offset; a pole-like
    stream (+1 per step) gives c = 1 with either."""
    largest = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="largest", ending_floor=False)
    median = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    for t in (largest, median):
        _shift(t, *LANDER)
    assert float(largest.step_reward_cap) == pytest.approx(100.0)
    assert float(median.step_reward_cap) == 0.0
    crash = ([-100.0], [True])
    assert _shift(largest, *crash).item() == pytest.approx(-100.5 - GAMMA * 0.5 / (1 - GAMMA))
    assert _shift(median, *crash).item() == pytest.approx(-100.5)  # plain: V_T = 0
    pole = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    _shift(pole, *POLE)
    assert float(pole.step_reward_cap) == pytest.approx(1.0)
    fall = _shift(pole, [1.0], [True]).item()
    assert fall == pytest.approx(0.5 - GAMMA * 0.5 / (1 - GAMMA))  # B <= c: the closed form


def test_median_cap_fills_its_sample_then_stays():
    from torchrl_coin.transforms._step_cap import CAP_SAMPLE

    t = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    ones = torch.ones(CAP_SAMPLE, 1)
    t.observe_rewards(ones, terminated=torch.zeros(CAP_SAMPLE, 1, dtype=torch.bool))
    assert int(t.cap_sample_count) == CAP_SAMPLE and float(t.step_reward_cap) == 1.0
    t.observe_rewards(torch.full((5, 1), 9.0), terminated=torch.zeros(5, 1, dtype=torch.bool))
    assert float(t.step_reward_cap) == 1.0  # full: later steps do not move it
    # an n-step reward counts as its mean discounted per-step reward
    n = RewardOffset(0.0, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    batch = _batch([2.0 * (1 + GAMMA)], [False])
    batch["steps_to_next_obs"] = torch.tensor([[2]])
    n.inv(batch)
    assert float(n.step_reward_cap) == pytest.approx(2.0, rel=1e-5)


def test_median_cap_state_dict_round_trip_and_old_state_dicts():
    t = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    _shift(t, *POLE)
    restored = RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    restored.load_state_dict(t.state_dict())
    assert int(restored.cap_sample_count) == 5 and float(restored.step_reward_cap) == 1.0
    old = {"offset": torch.tensor(0.5)}  # written before the cap and its sample existed
    fresh = RewardOffset(0.0, terminal="capped", gamma=GAMMA, cap="median", ending_floor=False)
    fresh.load_state_dict(old)
    assert float(fresh.offset) == 0.5 and int(fresh.cap_sample_count) == 0
    assert "cap" in repr(t)


def test_median_cap_bad_arguments():
    with pytest.raises(ValueError, match="terminal='capped'"):
        RewardOffset(0.5, terminal="closed-form", gamma=GAMMA, cap="median")
    with pytest.raises(ValueError, match="cap must be one of"):
        RewardOffset(0.5, terminal="capped", gamma=GAMMA, cap="mean", ending_floor=False)
    DQNConfig(terminal="closed-form").validate()  # the median cap is read only when capped
    with pytest.raises(ValueError, match="terminal_cap"):
        DQNConfig(terminal="capped", terminal_cap="mean").validate()
    DQNConfig(strategy="dual-coin", terminal="capped", terminal_cap="median").validate()


def test_the_recipe_builds_the_median_cap_and_start():
    from torchrl_coin.training import make_env
    from torchrl_coin.training.strategies import get_strategy

    config = DQNConfig(
        strategy="dual-coin",
        terminal="capped",
        terminal_cap="median",
        start_basis="median",
        bonus_rule="start",
        initial_fraction=1.0,
    )
    parts = get_strategy("dual-coin").build(config, make_env("CartPole-v1"))
    assert parts.offset.terminal == "capped" and parts.offset.cap == "median"


def test_start_floor_raises_the_initial_offset_where_nothing_scales_the_start():
    """With the median start a task whose median step pays 0 or less keeps the initial
    offset, unless a floor above it is given: then the start is the floor."""
    torch.manual_seed(0)
    for stream in (LANDER, GOAL):
        coin = _start(_coin(basis="median", floor=0.5), stream)
        assert coin.offset == pytest.approx(0.5)
        assert coin.scale.start_offset_value == pytest.approx(0.5)
    pole = _start(_coin(basis="median", floor=0.5), POLE)
    assert pole.offset == pytest.approx(1.0)  # the median step's 1 is above the floor
    low = _start(_coin(basis="median", floor=0.05), LANDER)
    assert low.offset == pytest.approx(0.1)  # the initial eps_b is above the floor
