"""The DQN loop's baselines, environments and evaluation (the six-domain suite's pieces)."""

from __future__ import annotations

import pytest
import torch

from torchrl_coin.training import DQNConfig, make_env, train_dqn

TINY = dict(total_steps=400, learning_starts=100, hidden=(16,), seed=0)


@pytest.mark.parametrize("strategy", ["boltzmann", "optimistic-norm"])
def test_new_baselines_train(strategy):
    res = train_dqn(DQNConfig(strategy=strategy, **TINY))
    assert res.episode_returns and all(r > 0 for r in res.episode_returns)
    assert res.iterations == 0


def test_boltzmann_temperature_anneals_and_actions_vary():
    import torchrl_coin.training.strategies as strategies

    seen = {}
    orig = strategies.BoltzmannModule

    class Spy(orig):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            seen["module"] = self

    strategies.BoltzmannModule = Spy
    try:
        cfg = DQNConfig(
            strategy="boltzmann",
            temperature_init=2.0,
            temperature_end=0.1,
            eps_fraction=0.5,
            **TINY,
        )
        train_dqn(cfg)
    finally:
        strategies.BoltzmannModule = orig
    assert float(seen["module"].temperature) == pytest.approx(0.1)


def test_greedy_evaluation_is_recorded():
    res = train_dqn(DQNConfig(eval_every=200, eval_episodes=2, **TINY))
    assert res.eval_steps == [200, 400]
    assert len(res.eval_returns) == 2 and all(r >= 8 for r in res.eval_returns)


@pytest.mark.parametrize(
    "env_id,obs",
    [
        ("MiniGrid-Empty-Random-6x6-v0", 147),
        ("MiniGrid-MultiRoom-N2-S4-v0", 147),
        ("LunarLander-v3", 8),
    ],
)
def test_benchmark_envs(env_id, obs):
    pytest.importorskip("minigrid" if "MiniGrid" in env_id else "Box2D")
    env = make_env(env_id, 0)
    td = env.rollout(50)
    assert td["observation"].shape[-1] == obs and td["observation"].dtype == torch.float32
    if "MiniGrid" in env_id:
        # time limits are truncation: the episode ends truncated, not terminated
        long = env.rollout(500, break_when_any_done=True)
        last = long[-1]["next"]
        assert bool(last["done"]) and (bool(last["truncated"]) or float(last["reward"]) > 0)
        assert not (bool(last["terminated"]) and float(last["reward"]) == 0)


def test_minigrid_trains():
    pytest.importorskip("minigrid")
    res = train_dqn(DQNConfig(env_id="MiniGrid-Empty-Random-6x6-v0", strategy="dual-coin", **TINY))
    assert res.episode_returns


@pytest.mark.parametrize(
    "extra",
    [
        dict(double_dqn=True),
        dict(n_steps=3),
        dict(double_dqn=True, n_steps=3),
        dict(prioritized=True),
        dict(prioritized=True, n_steps=3, double_dqn=True),
    ],
)
@pytest.mark.slow
def test_value_family_options_train_with_coin(extra):
    res = train_dqn(DQNConfig(strategy="dual-coin", **extra, **TINY))
    assert res.episode_returns


def test_bad_new_options():
    for bad in (dict(eval_every=-1), dict(temperature_init=0.0), dict(n_steps=0)):
        with pytest.raises(ValueError):
            train_dqn(DQNConfig(**{**TINY, **bad}))
    with pytest.raises(ValueError, match="strategy"):
        DQNConfig(strategy="ucb").validate()


def test_on_start_hands_over_the_runs_parts():
    from torchrl_coin import DualCOIN, RewardOffset
    from torchrl_coin.training import DQNConfig, train_dqn

    seen = {}
    res = train_dqn(
        DQNConfig(total_steps=300, learning_starts=100, hidden=(16,)), on_start=seen.update
    )
    assert isinstance(seen["coin"], DualCOIN) and isinstance(seen["offset"], RewardOffset)
    assert seen["frames"] == 0 and len(seen["replay_buffer"]) == 300
    assert seen["coin"].iterations == res.iterations


def test_dual_coin_egreedy_dithers_and_raises_the_offset():
    """dual-coin-egreedy: the epsilon-greedy module after the greedy actor (annealed from
    eps_init), dual-COIN's offset in the buffer and its controller iterating; DQNLoss."""
    from torchrl.modules import EGreedyModule

    from torchrl_coin.coin import ScheduleTrigger
    from torchrl_coin.training.config import resolved_loss

    seen = {}
    config = DQNConfig(
        strategy="dual-coin-egreedy",
        trigger=ScheduleTrigger(5),
        bonus_rule=0.2,
        initial_fraction=None,  # the offset starts at eps_b = 0.1
        **TINY,
    )
    res = train_dqn(config, on_start=seen.update)
    explore = [m for m in seen["policy"].modules() if isinstance(m, EGreedyModule)]
    assert len(explore) == 1 and float(explore[0].eps) < config.eps_init  # annealed
    assert res.iterations >= 1 and res.iterations == seen["coin"].iterations
    assert float(seen["offset"].offset) == pytest.approx(0.1 + 0.2 * res.iterations)
    assert resolved_loss(config) == "dqn"


def test_defaults_are_the_confirmed_candidate():
    """coin-ending-egreedy (benchmarks/results/coin_confirm/): the median start floored at
    0.5, the start bonus, the converged trigger, the floored median-capped terminal value,
    TorchRL's DQNLoss and annealed epsilon-greedy acting, in DualCOIN and in the recipe;
    the reference code's behaviour stays one argument each."""
    from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
    from torchrl.modules import MLP, EGreedyModule, QValueActor
    from torchrl.objectives import DQNLoss

    from torchrl_coin import DualCOIN, RewardOffset
    from torchrl_coin.coin import ConvergedTrigger, OneShotTrigger, ReferenceBonus, StartBonus
    from torchrl_coin.training import DQNConfig, make_env
    from torchrl_coin.training.config import config_dict, resolved_loss
    from torchrl_coin.training.strategies import get_strategy, terminal_mode

    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[8]), in_keys=["observation"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=0.99)
    off = RewardOffset(terminal="capped", cap="median", ending_floor=True, gamma=0.99)
    coin = DualCOIN.from_loss(loss, ReplayBuffer(storage=LazyTensorStorage(10), transform=off))
    assert isinstance(coin.trigger, ConvergedTrigger)
    assert isinstance(getattr(coin.bonus_rule, "rule", coin.bonus_rule), StartBonus)
    assert coin.start.fraction == 1.0 and not coin.initialised  # B0 once learning begins
    assert coin.start.basis == "median" and coin.start.floor == 0.5
    old = DualCOIN(
        RewardOffset(terminal="plain"),
        torch.nn.Identity(),
        object(),
        gamma=0.99,
        trigger="one-shot",
        bonus_rule="reference",
        start=None,
    )
    assert isinstance(old.trigger, OneShotTrigger) and isinstance(old.bonus_rule, ReferenceBonus)
    cfg = DQNConfig()
    assert cfg.strategy == "dual-coin-egreedy"
    assert cfg.trigger == "converged" and cfg.bonus_rule == "start"
    assert cfg.initial_fraction == 1.0 and cfg.start_basis == "median" and cfg.start_floor == 0.5
    assert terminal_mode(cfg) == "capped" and cfg.terminal_cap == "median"
    parts = get_strategy(cfg.strategy).build(cfg, make_env("CartPole-v1"))
    assert isinstance(parts.explore, EGreedyModule) and parts.controller is not None
    assert parts.offset.terminal == "capped" and parts.offset.cap == "median"
    assert parts.offset.ending_floor
    assert terminal_mode(DQNConfig(terminal="closed-form")) == "closed-form"
    assert terminal_mode(DQNConfig(terminal="plain")) == "plain"
    assert resolved_loss(cfg) == "dqn" and config_dict(cfg)["loss"] == "dqn"
    assert resolved_loss(DQNConfig(strategy="dual-coin")) == "dqn"
    assert resolved_loss(DQNConfig(strategy="egreedy", loss="all-action")) == "all-action"


def test_a_registered_strategy_is_trained_by_name(monkeypatch):
    from torchrl_coin import RewardOffset
    from torchrl_coin.training import STRATEGIES, StrategyParts, register_strategy
    from torchrl_coin.training import strategies as registry

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # undone after
    built = []

    @register_strategy("constant-offset", default_loss="all-action")
    def constant_offset(config, env):
        built.append(config.seed)
        return StrategyParts(offset=RewardOffset(0.25, gamma=config.gamma, terminal="plain"))

    cfg = DQNConfig(strategy="constant-offset", total_steps=200, learning_starts=100, hidden=(8,))
    res = train_dqn(cfg)
    assert built == [0] and res.final_offset == 0.25 and res.iterations == 0
    from torchrl_coin.training import config_dict

    assert config_dict(cfg)["loss"] == "all-action"  # the strategy's default loss
    assert "constant-offset" not in STRATEGIES  # the built-in names only
    with pytest.raises(ValueError, match="registered already"):
        register_strategy("egreedy")(constant_offset)
    with pytest.raises(ValueError, match="unknown strategy 'nope'"):
        DQNConfig(strategy="nope").validate()


def test_greedy_td_trigger_by_name_with_the_learned_absorbing_value():
    # the continual study's configuration through the recipe: greedy acting, Definition 5
    # on the latest collected transitions, the paper's bonus, the lagging terminal value
    from torchrl_coin.coin import GreedyTDTrigger
    from torchrl_coin.experimental import AbsorbingRewardOffset

    got = {}
    cfg = DQNConfig(
        strategy="dual-coin",
        loss="dqn",
        terminal="absorbing",
        trigger="greedy-td",
        trigger_options={"threshold": 0.2, "min_updates": 100, "check_every": 100},
        bonus_rule="paper",
        initial_fraction=None,
        **{**TINY, "total_steps": 800},
    )
    res = train_dqn(cfg, on_start=got.update)
    trigger, offset = got["coin"].trigger, got["offset"]
    assert isinstance(trigger, GreedyTDTrigger) and trigger.threshold == 0.2
    assert isinstance(offset, AbsorbingRewardOffset) and offset.terminal == "absorbing"
    assert trigger.updates > 0  # its checks were reached
    assert float(offset.absorbing_value) < 0.0  # advanced by the learner's updates
    assert res.iterations == trigger.fired_count
    with pytest.raises(TypeError):
        train_dqn(
            DQNConfig(
                strategy="dual-coin", trigger="greedy-td", trigger_options={"window": 3}, **TINY
            )
        )
