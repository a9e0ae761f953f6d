"""The Figure 2 benchmark's job split: every run appears once, and splitting changes no result."""

import pytest
import torch

from coinbench.bridge import PANELS, STRATEGIES, Config, Panel, make_groups, run_group


def test_make_groups_covers_every_panel_strategy_once():
    jobs = make_groups(list(PANELS))
    seen = [(p.name, s) for panels, strategies in jobs for p in panels for s in strategies]
    assert sorted(seen) == sorted((p.name, s) for p in PANELS for s in STRATEGIES)
    assert len(seen) == len(set(seen))
    for panels, strategies in jobs:
        assert len({(p.H, p.nonstationary) for p in panels}) == 1  # one env per job
        assert strategies and list(strategies) == [s for s in STRATEGIES if s in strategies]
    # H = 31 is split (Boltzmann apart), largest H first, the split-off job first
    assert [(panels[0].H, strategies) for panels, strategies in jobs[:2]] == [
        (31, ("boltzmann",)),
        (31, tuple(s for s in STRATEGIES if s != "boltzmann")),
    ]
    assert [panels[0].H for panels, _ in jobs] == sorted((p[0].H for p, _ in jobs), reverse=True)
    # the seeds: every job runs all of them, so each (panel, strategy, seed) is in one job
    assert make_groups(list(PANELS), apart={}) == [
        ([p for p in PANELS if h == p.H], STRATEGIES) for h in (31, 15, 7)
    ]


def test_make_groups_custom_split_and_strategies():
    jobs = make_groups(list(PANELS[:2]), ("ucb1", "coin"), apart={15: ("coin", "other")})
    assert [s for _, s in jobs] == [("coin",), ("ucb1",)]


def _tiny():
    cfg = Config(episodes=25, seeds=2)
    panels = [Panel("t_det", 7, 0.0, False, 8, "x"), Panel("t_stoch", 7, 0.25, False, 8, "x")]
    return cfg, panels


def test_split_runs_are_bit_identical_to_one_run():
    cfg, panels = _tiny()
    whole = run_group(panels, cfg)
    assert whole["strategies"] == list(STRATEGIES)
    for k, name in enumerate(STRATEGIES):
        alone = run_group(panels, cfg, strategies=(name,))
        assert alone["strategies"] == [name]
        for p in panels:
            assert alone["returns"][p.name].shape == (1, cfg.seeds, cfg.episodes)
            assert torch.equal(alone["returns"][p.name][0], whole["returns"][p.name][k]), name
            assert alone["copy_steps"][p.name][name] == whole["copy_steps"][p.name][name]
            if name == "coin":
                assert alone["coin_iterations"] == whole["coin_iterations"]
    # a split-off job lays out only what it needs: curious shares eps-greedy's generator
    assert run_group(panels, cfg, strategies=("curious",))["copies"] == 2 * 2 * cfg.seeds
    assert run_group(panels, cfg, strategies=("eps-greedy",))["copies"] == 2 * 2 * cfg.seeds


def test_copy_steps_and_errors():
    cfg, panels = _tiny()
    res = run_group(panels, cfg, strategies=("optimistic", "coin"))
    steps = [x for d in res["copy_steps"].values() for v in d.values() for x in v]
    assert len(steps) == 2 * 2 * cfg.seeds
    assert min(steps) >= cfg.episodes and max(steps) <= res["batched_steps"]
    assert res["steps"] == res["batched_steps"] * res["copies"]
    with pytest.raises(ValueError, match="subset"):
        run_group(panels, cfg, strategies=("sarsa",))
    with pytest.raises(ValueError, match="subset"):
        run_group(panels, cfg, strategies=())
