"""Where the recipe puts its parts (``DQNConfig.device``), that they follow ``.to(device)``,
and the compiled update step (``DQNConfig.compile``).

``meta`` stands in for an accelerator: it places tensors without data, so a test can
check placement (not training) without a GPU.
"""

from __future__ import annotations

import time

import pytest
import torch
from _versions import NEEDS_TENSORDICT_015

from torchrl_coin.cli import main
from torchrl_coin.training import DQNConfig, PolyakUpdate, train_dqn
from torchrl_coin.training._device import resolve_device
from torchrl_coin.training._pipeline import build_pipeline


def _tensors(module: torch.nn.Module) -> list[torch.Tensor]:
    return [*module.parameters(), *module.buffers()]


# (dual-COIN's controller reads the loss's gamma as a number, which meta tensors lack)
@pytest.mark.parametrize("strategy", ["egreedy", "boltzmann", "reward-shift"])
@pytest.mark.parametrize("loss", ["dqn", "all-action"])
def test_learner_and_policy_on_the_device_env_and_buffer_on_the_cpu(strategy, loss, monkeypatch):
    from torchrl_coin.training import _pipeline

    # SoftUpdate's construction compares tensors with an op meta tensors lack
    # (aten::is_set_to); on a real device it runs: the next test moves one to meta
    monkeypatch.setattr(_pipeline, "PolyakUpdate", lambda loss, tau: None)
    p = build_pipeline(DQNConfig(device="meta", hidden=(8,), strategy=strategy, loss=loss))
    assert p.device == torch.device("meta")
    for part in (p.qnet, p.policy, p.loss):
        devices = {t.device.type for t in _tensors(part)}
        assert devices == {"meta"}, f"{type(part).__name__} has tensors on {devices}"
    assert p.loss.value_estimator.gamma.device.type == "meta"
    # the loss trains the network's own parameters, and the optimizer steps them
    net = {id(t) for t in p.qnet.parameters()}
    assert net <= {id(t) for t in p.loss.parameters()}
    assert {id(t) for g in p.optim.param_groups for t in g["params"]} == {
        id(t) for t in p.loss.parameters()
    }
    assert p.env.device in (None, torch.device("cpu"))  # None: no device of its own (CPU)
    assert torch.device(p.rb.storage.device) == torch.device("cpu")
    if p.offset is not None:  # the buffer's transform stays with the buffer
        assert p.offset.offset.device.type == "cpu"


@NEEDS_TENSORDICT_015
def test_the_loss_and_its_target_update_follow_to_device():
    p = build_pipeline(DQNConfig(hidden=(8,), strategy="egreedy"))
    p.loss.to("meta")
    devices = {t.device.type for t in _tensors(p.loss)}
    assert devices == {"meta"}, f"the loss left tensors on {devices}"
    assert p.loss.value_estimator.gamma.device.type == "meta"
    assert isinstance(p.updater, PolyakUpdate)
    p.updater.step()  # moves the loss's meta tensors, no CPU copy left behind
    src, dst = p.updater._current_pairs()
    targets = list(p.loss.target_value_network_params.values(True, True))
    assert len(dst) == len(targets) and all(any(d is t for t in targets) for d in dst)
    assert {t.device.type for t in [*src, *dst]} == {"meta"}


@pytest.mark.parametrize("device", ["gpu", "cuda:x", "", "cpu0"])
def test_a_bad_device_is_a_clear_error(device, capsys):
    with pytest.raises(ValueError, match="device must be a torch device such as 'cpu', 'cuda'"):
        DQNConfig(device=device).validate()
    assert main(["train", "--device", device, "--steps", "10", "--out", "/nonexistent"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--device" in err and "'cuda:0'" in err


def test_auto_and_named_devices_resolve():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected


def test_meta_cannot_train():
    with pytest.raises(ValueError, match="holds no data"):
        train_dqn(DQNConfig(device="meta", total_steps=10))


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a GPU")
def test_cuda_without_a_gpu_says_what_to_use():
    with pytest.raises(ValueError, match="use device='cpu'"):
        train_dqn(DQNConfig(device="cuda", total_steps=10))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("prioritized", [False, True])
def test_a_short_cuda_run_trains_on_the_gpu(prioritized):
    seen = {}
    res = train_dqn(
        DQNConfig(
            device="cuda",
            total_steps=300,
            learning_starts=100,
            hidden=(16,),
            prioritized=prioritized,
            eval_every=300,
            eval_episodes=1,
        ),
        on_start=seen.update,
    )
    assert len(res.episode_returns) > 0 and len(res.eval_returns) == 1
    assert {t.device.type for t in seen["loss"].parameters()} == {"cuda"}
    assert str(seen["replay_buffer"].storage.device) == "cpu"


def test_unknown_compile_mode_is_a_clear_error():
    with pytest.raises(ValueError, match="compile_mode"):
        DQNConfig(compile=True, compile_mode="fastest").validate()


@pytest.mark.slow
def test_a_short_compiled_run_learns_like_the_plain_one():
    """``compile=True`` (``torch.compile`` of the update step, on the CPU here) trains;
    the compiled step computes the same update, so the first episodes, which end before
    rounding can change an action, agree with the uncompiled run."""
    cfg = dict(total_steps=200, learning_starts=50, hidden=(8,), seed=0, strategy="egreedy")
    t0 = time.perf_counter()
    compiled = train_dqn(DQNConfig(compile=True, **cfg))
    took = time.perf_counter() - t0
    plain = train_dqn(DQNConfig(**cfg))
    assert len(compiled.episode_returns) > 3
    assert compiled.episode_returns[:3] == plain.episode_returns[:3]
    print(f"compiled run: {took:.1f} s")
