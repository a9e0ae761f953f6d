"""The quick-start throughput benchmark runs the README's loop with and without COIN in
lockstep, and COIN acts in it."""

from __future__ import annotations

import json

import pytest
import quickstart_throughput  # benchmarks/ is on the path (conftest.py)


def test_the_quickstart_loop_with_coin_sets_its_start_offset_from_the_data():
    out = quickstart_throughput.quickstart_loop(True, 800)
    assert out["offset_started"] and out["offset"] > 0
    assert out["episodes"] > 0
    plain = quickstart_throughput.quickstart_loop(False, 800)
    assert plain["offset"] == 0.0 and plain["episodes"] > 0


def test_the_benchmark_writes_the_ratio_per_repeat_and_which_package_ran(tmp_path):
    path = tmp_path / "q.json"
    argv = ["--frames", "800", "--from-step", "600", "--repeats", "1", "--json", str(path)]
    assert quickstart_throughput.main(argv) == 0
    out = json.loads(path.read_text())
    assert out["sides"] == ["coin", "egreedy"] and len(out["ratios"]) == 1
    rep = out["repeats"][0]["sides"]
    assert rep["coin"]["steps"] == rep["egreedy"]["steps"] == 800
    assert out["ratios"][0] == pytest.approx(
        rep["egreedy"]["us_per_step_after"] / rep["coin"]["us_per_step_after"]
    )
    assert rep["coin"]["offset_started"] and not rep["egreedy"]["offset_started"]
    assert out["package"]["path"] and "commit" in out["package"]
    calls = {side: rep[side]["calls_us_per_step"] for side in ("coin", "egreedy")}
    assert set(calls["coin"]) == {
        "buffer.extend",
        "buffer.sample",
        "coin.observe",
        "coin.observe_loss",
        "coin.step",
    }
    assert set(calls["egreedy"]) == {"buffer.extend", "buffer.sample"}
    summary = out["repeats"][0]["coin_calls"]
    controller = sum(v for k, v in calls["coin"].items() if k.startswith("coin."))
    assert summary["controller"] == pytest.approx(controller) and controller > 0
    total = rep["egreedy"]["us_per_run_step"]
    assert summary["ratio_by_coin_calls"] == pytest.approx(total / (total + summary["total"]))
    assert out["ratios_by_coin_calls"] == [summary["ratio_by_coin_calls"]]


@pytest.mark.slow
def test_the_check_runs_epsilon_greedy_on_both_sides(tmp_path):
    path = tmp_path / "q.json"
    argv = ["--frames", "700", "--from-step", "600", "--repeats", "1", "--check"]
    assert quickstart_throughput.main([*argv, "--json", str(path)]) == 0
    rep = json.loads(path.read_text())["repeats"][0]["sides"]
    assert set(rep) == {"egreedy", "egreedy, again"}
    assert not any(side["offset_started"] for side in rep.values())


def test_a_run_shorter_than_its_warm_up_is_refused():
    with pytest.raises(SystemExit):
        quickstart_throughput.main(["--frames", "500", "--from-step", "1000"])


def test_the_benchmark_loop_has_the_readme_quickstart_settings():
    import inspect

    from test_quickstart import readme_block

    def normal(text: str) -> str:
        return " ".join(text.lower().split())

    readme = normal(readme_block())
    loop = normal(inspect.getsource(quickstart_throughput.quickstart_loop))
    settings = [
        'TransformedEnv(GymEnv("CartPole-v1"), Compose(StepCounter(), RewardSum()))',
        "MLP(out_features=2, num_cells=[64, 64])",
        "ReplayBuffer(storage=LazyTensorStorage(50_000), batch_size=32, transform=offset)",
        "DQNLoss(qnet, action_space=env.action_spec, delay_value=True)",
        "make_value_estimator(gamma=0.99)",
        "DualCOIN.from_loss(loss_module, buffer)",
        "SoftUpdate(loss_module, tau=0.005)",
        "torch.optim.Adam(loss_module.parameters(), lr=1e-3)",
        "EGreedyModule(env.action_spec, eps_end=0.05, annealing_num_steps=TOTAL_FRAMES // 5)",
        "frames_per_batch=10",
        "init_random_frames=500",
        "auto_register_policy_transforms=False",
        "explore.step(batch.numel())",
        "buffer.extend(batch)",
        "for _ in range(batch.numel()):",
        "sample = buffer.sample()",
        'loss = loss_module(sample)["loss"]',
        "target_update.step()",
        ".observe_loss(sample)",
    ]
    for setting in settings:
        assert normal(setting) in readme, f"README quick start: {setting!r}"
        assert normal(setting) in loop, f"quickstart_throughput.quickstart_loop: {setting!r}"
