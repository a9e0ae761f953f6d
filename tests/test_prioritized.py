"""The pure-torch prioritized sampler (the fallback of ``prioritized_sampler``), alone and with
DQNLoss + dual-COIN; the choice between it and TorchRL's sampler."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import PrioritizedSampler
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin import DualCOIN, RewardOffset, replay
from torchrl_coin.coin import ScheduleTrigger
from torchrl_coin.envs import BridgeEnv
from torchrl_coin.replay._torch_prioritized import TorchPrioritizedSampler

GAMMA = 0.9


def filled_buffer(priorities, *, alpha=1.0, beta=1.0, eps=0.0, generator=None, **kwargs):
    n = len(priorities)
    sampler = TorchPrioritizedSampler(n, alpha, beta, eps=eps, generator=generator, **kwargs)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(n), sampler=sampler, batch_size=4)
    rb.extend(TensorDict(obs=torch.arange(float(n)), batch_size=[n]))
    rb.update_priority(torch.arange(n), torch.as_tensor(priorities, dtype=torch.float))
    return rb, sampler


def state_of(sampler):
    sd = sampler.state_dict()
    return {k: (v.clone() if isinstance(v, torch.Tensor) else v) for k, v in sd.items()}


def assert_same_state(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


# ------------------------------------------------------------------ sampling
def test_sampling_frequencies_match_priority_proportions():
    priorities = torch.tensor([0.1, 0.5, 1.0, 2.0, 4.0, 0.0, 3.0, 0.25])
    alpha, eps, draws = 0.7, 1e-3, 200_000
    rb, sampler = filled_buffer(
        priorities, alpha=alpha, eps=eps, generator=torch.Generator().manual_seed(0)
    )
    index, _ = sampler.sample(rb.storage, draws)
    counts = torch.bincount(index, minlength=len(priorities)).double()
    p = (priorities.double() + eps) ** alpha
    expected = draws * p / p.sum()
    chi2 = float(((counts - expected) ** 2 / expected).sum())
    # 7 degrees of freedom: P(chi2 > 30) is about 1e-4
    assert chi2 < 30, (chi2, counts, expected)


def test_sampling_covers_the_filled_part_only_across_blocks():
    # capacity 23: blocks of 4 items, the filled part (10 items) ends inside the third block
    sampler = TorchPrioritizedSampler(
        23, alpha=1.0, beta=1.0, eps=0.0, generator=torch.Generator().manual_seed(1)
    )
    assert sampler._sums.block == 4
    rb = ReplayBuffer(storage=LazyTensorStorage(23), sampler=sampler)
    rb.extend(torch.arange(10.0))
    priorities = torch.tensor([3.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 2.0, 0.25])
    rb.update_priority(torch.arange(10), priorities)
    rb.update_priority(torch.tensor([10, 11, 20]), 100.0)  # past the filled part: ignored
    draws = 100_000
    index, info = sampler.sample(rb.storage, draws)
    counts = torch.bincount(index, minlength=23).double()
    assert counts[10:].sum() == 0 and counts[:10][priorities == 0].sum() == 0
    positive = priorities > 0
    expected = draws * priorities[positive].double() / priorities.sum()
    chi2 = float(((counts[:10][positive] - expected) ** 2 / expected).sum())
    assert chi2 < 25, (chi2, counts, expected)  # 5 degrees of freedom: P(chi2 > 25) ~ 1e-4
    # weights are normalised by the smallest positive priority of the filled part (0.25)
    torch.testing.assert_close(info["priority_weight"], 0.25 / priorities[index])


def test_alpha_zero_is_uniform_and_zero_priority_is_never_drawn():
    rb, sampler = filled_buffer([1.0, 100.0, 0.0, 5.0], alpha=0.0)
    index, info = sampler.sample(rb.storage, 40_000)
    counts = torch.bincount(index, minlength=4).double()
    assert torch.allclose(counts / 40_000, torch.full((4,), 0.25, dtype=torch.double), atol=0.01)
    assert torch.equal(info["priority_weight"], torch.ones(40_000))
    sampler.alpha = 1.0  # exact: raw priorities are kept
    index, _ = sampler.sample(rb.storage, 10_000)
    assert not (index == 2).any()
    assert sampler.sample(rb.storage, 10_000)[0].bincount(minlength=4)[1] > 9_000


def test_weights_match_hand_computation():
    priorities = [1.0, 2.0, 4.0, 8.0, 0.5]
    alpha, beta, eps = 0.5, 0.4, 0.01
    rb, sampler = filled_buffer(priorities, alpha=alpha, beta=beta, eps=eps)
    index, info = sampler.sample(rb.storage, 64)
    N = len(priorities)
    P = [(p + eps) ** alpha for p in priorities]
    P = [x / sum(P) for x in P]
    w = [(N * x) ** -beta for x in P]
    expected = torch.tensor([w[i] / max(w) for i in index.tolist()])
    torch.testing.assert_close(info["priority_weight"], expected, rtol=1e-5, atol=0)
    assert set(info) == {"priority_weight"}
    # through the buffer: the sample carries the same weights, under TorchRL's key
    sample = rb.sample()
    expected = torch.tensor([w[i] / max(w) for i in sample["index"].tolist()])
    torch.testing.assert_close(sample["priority_weight"], expected, rtol=1e-5, atol=0)


def test_plain_replay_buffer_and_weights_over_the_filled_part_only():
    sampler = TorchPrioritizedSampler(100, alpha=1.0, beta=1.0, eps=0.0)
    rb = ReplayBuffer(storage=LazyTensorStorage(100), sampler=sampler, batch_size=8)
    rb.extend(torch.arange(3.0))
    rb.update_priority(torch.tensor([0, 1, 2]), torch.tensor([2.0, 4.0, 8.0]))
    data, info = rb.sample(return_info=True)
    assert set(info) == {"priority_weight", "index"}
    assert torch.equal(data, info["index"].float())
    torch.testing.assert_close(info["priority_weight"], 2.0 / 2.0 ** (1 + info["index"]).float())


def test_generator_sources():
    rb, sampler = filled_buffer([1.0, 2.0, 3.0, 4.0], generator=torch.Generator().manual_seed(3))
    a = sampler.sample(rb.storage, 50)[0]
    sampler._generator.manual_seed(3)
    torch.manual_seed(123)  # the sampler's own generator, not the global RNG
    assert torch.equal(sampler.sample(rb.storage, 50)[0], a)
    # the replay buffer's generator, when the sampler has none
    outs = []
    for _ in range(2):
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(4),
            sampler=TorchPrioritizedSampler(4, 1.0, 1.0),
            generator=torch.Generator().manual_seed(5),
        )
        rb.extend(TensorDict(obs=torch.arange(4.0), batch_size=[4]))
        torch.manual_seed(len(outs))
        outs.append(rb.sample(50)["index"])
    assert torch.equal(outs[0], outs[1])
    # else the global torch RNG
    rb, sampler = filled_buffer([1.0, 2.0, 3.0, 4.0])
    torch.manual_seed(7)
    a = sampler.sample(rb.storage, 50)[0]
    torch.manual_seed(7)
    assert torch.equal(sampler.sample(rb.storage, 50)[0], a)


# ---------------------------------------------------------------- priorities
def test_new_items_get_the_max_priority():
    sampler = TorchPrioritizedSampler(6, alpha=0.6, beta=0.4)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(6), sampler=sampler)
    assert sampler.default_priority == 1.0
    rb.extend(TensorDict(obs=torch.zeros(3), batch_size=[3]))
    assert torch.equal(sampler.priorities[:3], torch.ones(3))
    assert sampler.priorities[3:].isnan().all()  # never written
    rb.update_priority(torch.arange(3), torch.tensor([0.5, 3.0, 2.0]))
    rb.add(TensorDict(obs=torch.zeros(()), batch_size=[]))
    assert sampler.priorities[3] == 3.0
    rb.update_priority(torch.arange(4), torch.full((4,), 0.1))
    rb.extend(TensorDict(obs=torch.zeros(2), batch_size=[2]))
    # the max since construction (TorchRL's default), not the max in the buffer
    torch.testing.assert_close(sampler.priorities, torch.tensor([0.1] * 4 + [3.0] * 2))


def test_max_priority_within_buffer():
    sampler = TorchPrioritizedSampler(3, alpha=1.0, beta=1.0, max_priority_within_buffer=True)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(3), sampler=sampler)
    rb.extend(TensorDict(obs=torch.zeros(3), batch_size=[3]))
    rb.update_priority(torch.arange(3), torch.tensor([5.0, 0.2, 0.3]))
    rb.add(TensorDict(obs=torch.zeros(()), batch_size=[]))  # overwrites slot 0, the max
    torch.testing.assert_close(sampler.priorities, torch.tensor([0.3, 0.2, 0.3]))
    rb.update_priority(torch.tensor([1]), torch.tensor([0.05]))
    assert sampler.default_priority == pytest.approx(0.3)
    # random writes and updates: new items always get the max of the stored priorities
    gen = torch.Generator().manual_seed(0)
    sampler = TorchPrioritizedSampler(8, alpha=1.0, beta=1.0, max_priority_within_buffer=True)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(8), sampler=sampler)
    for _ in range(60):
        if len(rb) == 0 or torch.rand((), generator=gen) < 0.5:
            expected = 1.0  # nothing else stored
            k = int(torch.randint(1, 3, (), generator=gen))
            index = rb.extend(TensorDict(obs=torch.zeros(k), batch_size=[k]))
            others = torch.ones(8, dtype=torch.bool)
            others[index] = False
            others[len(rb) :] = False
            if others.any():
                expected = float(sampler.priorities[others].max())
            torch.testing.assert_close(sampler.priorities[index], torch.full((k,), expected))
        else:
            index = torch.randint(len(rb), (2,), generator=gen)
            rb.update_priority(index, torch.rand(2, generator=gen) * 5)
        assert sampler.default_priority == pytest.approx(float(sampler.priorities[: len(rb)].max()))


def test_update_priority_forms():
    rb, sampler = filled_buffer([1.0, 1.0, 1.0, 1.0])
    rb.update_priority(torch.tensor([1, 2]), 7.0)  # a scalar for all
    rb.update_priority(torch.tensor([0, 3]), torch.tensor([[2.0], [3.0]]))  # [B, 1]
    rb.update_priority(torch.tensor([-1, 2]), torch.tensor([9.0, 4.0]))  # -1 is skipped
    rb.update_priority(torch.tensor([1, 1, 1]), torch.tensor([5.0, 6.0, 0.5]))  # last wins
    rb.update_priority(3, 0.0)  # zero is allowed
    torch.testing.assert_close(sampler.priorities, torch.tensor([2.0, 0.5, 4.0, 0.0]))
    assert sampler.default_priority == 7.0
    rb.update_priority(torch.tensor([], dtype=torch.long), torch.tensor([]))  # no-op


@pytest.mark.parametrize(
    ("index", "priority", "error", "match"),
    [
        (torch.tensor([0, 1]), torch.tensor([1.0, math.nan]), ValueError, "finite"),
        (torch.tensor([0, 1]), torch.tensor([math.inf, 1.0]), ValueError, "finite"),
        (torch.tensor([0, 1]), torch.tensor([2.0, -0.5]), ValueError, ">= 0"),
        (torch.tensor([0, 1]), -1.0, ValueError, ">= 0"),
        (torch.tensor([0, 1]), torch.tensor([1.0, 2.0, 3.0]), ValueError, "one per index"),
        (torch.tensor([0.0, 1.0]), torch.tensor([1.0, 2.0]), ValueError, "integers"),
        (torch.tensor([0, 4]), torch.tensor([1.0, 2.0]), IndexError, "out of range"),
        (torch.tensor([0, 1]), torch.tensor([True, False]), ValueError, "real numbers"),
    ],
)
def test_bad_priorities_raise_and_leave_the_state_unchanged(index, priority, error, match):
    rb, sampler = filled_buffer([1.0, 2.0, 3.0, 0.5])
    before = state_of(sampler)
    with pytest.raises(error, match=match):
        sampler.update_priority(index, priority)
    with pytest.raises(error, match=match):
        rb.update_priority(index, priority)
    assert_same_state(before, sampler.state_dict())
    assert sampler.default_priority == 3.0


def test_constructor_checks():
    for kwargs, match in [
        ({"alpha": -1.0}, "alpha"),
        ({"beta": math.nan}, "beta"),
        ({"eps": -1e-3}, "eps"),
        ({"reduction": "sum"}, "reduction"),
        ({"dtype": torch.int64}, "dtype"),
        ({"max_capacity": 0}, "max_capacity"),
        ({"generator": 3}, "generator"),
    ]:
        args = {"max_capacity": 4, "alpha": 0.6, "beta": 0.4, **kwargs}
        with pytest.raises(ValueError, match=match):
            TorchPrioritizedSampler(**args)
    s = TorchPrioritizedSampler(4, 0.6, 0.4)
    with pytest.raises(ValueError, match="beta"):
        s.beta = -0.1
    assert isinstance(s, PrioritizedSampler)  # so update_tensordict_priority acts on it


def test_empty_and_errors_on_sampling():
    rb, sampler = filled_buffer([1.0, 2.0])
    rb.empty()
    assert sampler.priorities.isnan().all() and sampler.default_priority == 1.0
    with pytest.raises(RuntimeError, match="empty"):
        sampler.sample(rb.storage, 2)
    rb.extend(TensorDict(obs=torch.zeros(2), batch_size=[2]))
    rb.update_priority(torch.arange(2), 0.0)
    sampler._eps = 0.0
    sampler.alpha = 2.0  # recompute with eps = 0: no positive mass left
    with pytest.raises(RuntimeError, match="positive priority"):
        rb.sample()


def test_multi_dimensional_storage():
    sampler = TorchPrioritizedSampler(12, alpha=1.0, beta=1.0, eps=0.0)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(12, ndim=2), sampler=sampler, batch_size=64
    )
    rb.extend(TensorDict(obs=torch.arange(12.0).reshape(4, 3), batch_size=[4, 3]))
    sample = rb.sample()
    assert sample["index"].shape == (64, 2)
    sample["td_error"] = sample["obs"]  # the priority of each item is its own value
    rb.update_tensordict_priority(sample)
    flat = sample["index"][:, 0] * rb.storage.shape[1] + sample["index"][:, 1]
    torch.testing.assert_close(sampler.priorities[flat], sample["obs"])
    before = state_of(sampler)
    outside = torch.tensor([[0, 0], [0, rb.storage.shape[1]]])  # flat 4 exists, but not [0, 4]
    with pytest.raises(IndexError, match="out of range"):
        rb.update_priority(outside, torch.tensor([1.0, 2.0]))
    assert_same_state(before, sampler.state_dict())


# --------------------------------------------------------------------- state
def test_state_dict_round_trip(tmp_path):
    rb, sampler = filled_buffer(
        [1.0, 2.0, 3.0, 4.0], alpha=0.6, beta=0.4, generator=torch.Generator().manual_seed(1)
    )
    sd = sampler.state_dict()
    torch.save(sd, tmp_path / "sd.pt")
    loaded = torch.load(tmp_path / "sd.pt", weights_only=True)
    other = TorchPrioritizedSampler(4, 0.9, 0.9, generator=torch.Generator().manual_seed(1))
    other.load_state_dict(loaded)
    assert_same_state(sd, other.state_dict())
    assert (other.alpha, other.beta, other.default_priority) == (0.6, 0.4, 4.0)
    assert torch.equal(other.sample(rb.storage, 20)[0], sampler.sample(rb.storage, 20)[0])
    # the state is decoupled from the dict it was loaded from
    loaded["_priorities"].fill_(0.0)
    assert other.priorities[0] == 1.0
    # dumps / loads (also what ReplayBuffer.dumps / loads call)
    sampler.dumps(tmp_path / "sampler")
    third = TorchPrioritizedSampler(4, 0.1, 0.1)
    third.loads(tmp_path / "sampler")
    assert_same_state(sd, third.state_dict())
    rb.dumps(tmp_path / "rb")
    rb2 = TensorDictReplayBuffer(
        storage=LazyTensorStorage(4), sampler=TorchPrioritizedSampler(4, 0.6, 0.4)
    )
    rb2.loads(tmp_path / "rb")
    torch.testing.assert_close(rb2.sampler.priorities, torch.tensor([1.0, 2.0, 3.0, 4.0]))
    rb3 = TensorDictReplayBuffer(
        storage=LazyTensorStorage(4), sampler=TorchPrioritizedSampler(4, 0.6, 0.4)
    )
    rb3.load_state_dict(rb.state_dict())
    torch.testing.assert_close(rb3.sampler.priorities, torch.tensor([1.0, 2.0, 3.0, 4.0]))
    with pytest.raises(ValueError, match="max_capacity"):
        TorchPrioritizedSampler(5, 0.6, 0.4).load_state_dict(sd)


# ----------------------------------------------------- DQNLoss + dual-COIN
def signed_td_errors(loss, qnet, data):
    """pred - target for every transition, with the loss's own networks."""
    with torch.no_grad():
        target = loss.value_estimator.value_estimate(
            data.clone(), target_params=loss.target_value_network_params
        ).squeeze(-1)
        q = qnet(data.clone())["action_value"]
        pred = q.gather(-1, data["action"].unsqueeze(-1)).squeeze(-1)
    return pred - target


def test_dqn_loop_with_dual_coin_updates_priorities_from_td_errors():
    torch.manual_seed(0)
    env = TransformedEnv(BridgeEnv(H=7, seed=0, batch_size=[4]), RewardSum())
    qnet = QValueActor(
        MLP(out_features=4, num_cells=[32]), in_keys=["observation"], spec=env.action_spec_unbatched
    )
    qnet(env.reset())
    loss = DQNLoss(qnet, action_space="categorical", delay_value=True)
    loss.make_value_estimator(gamma=GAMMA)
    updater = SoftUpdate(loss, eps=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    offset = RewardOffset(terminal="closed-form", gamma=GAMMA)
    sampler = TorchPrioritizedSampler(2000, alpha=0.6, beta=0.4)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(2000),
        sampler=sampler,
        batch_size=32,
        priority_key="td_error",
        transform=offset,
    )
    coin = DualCOIN(
        offset,
        qnet,
        rb,
        gamma=GAMMA,
        trigger=ScheduleTrigger(160, unit="steps"),
        bonus_rule="reference",
        start=None,
    )
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    shift_checked = False
    for _ in range(120):  # 480 frames
        with torch.no_grad():
            td = qnet(td)
        explore = torch.rand(4, generator=gen) < 0.3
        td["action"] = torch.where(explore, torch.randint(4, (4,), generator=gen), td["action"])
        transition, td = env.step_and_maybe_reset(td)
        transition = transition.exclude("action_value", "chosen_action_value")
        coin.observe(transition)
        rb.extend(transition)
        if len(rb) < 64:
            continue
        sample = rb.sample()
        assert sample["priority_weight"].max() <= 1.0 and (sample["priority_weight"] > 0).all()
        out = loss(sample)
        optim.zero_grad()
        out["loss"].backward()
        optim.step()
        updater.step()
        rb.update_tensordict_priority(sample)  # priorities <- the loss's squared TD errors
        coin.observe_loss(sample)
        unique = torch.unique(sample["index"])
        last = {int(i): float(e) for i, e in zip(sample["index"], sample["td_error"].squeeze(-1))}
        torch.testing.assert_close(
            sampler.priorities[unique], torch.tensor([last[int(i)] for i in unique])
        )
        if coin.trigger.ready() and not shift_checked:
            # a COIN iteration: every target drops by b (b / (1 - gamma) at terminal
            # transitions), so every TD error moves by that much; stored priorities stay
            stored = offset(rb.storage[torch.arange(len(rb))].clone())
            before = signed_td_errors(loss, qnet, stored)
            check = stored.clone()
            loss(check)  # DQNLoss's td_error is the squared TD error
            torch.testing.assert_close(check["td_error"].squeeze(-1), before**2)
            priorities = sampler.priorities
            b = coin.step()
            assert b is not None and b > 0
            after = signed_td_errors(loss, qnet, offset(rb.storage[torch.arange(len(rb))].clone()))
            terminated = stored["next", "terminated"].squeeze(-1)
            shift = torch.where(terminated, b / (1 - GAMMA), b)
            torch.testing.assert_close(after, before + shift, rtol=0, atol=1e-4)
            torch.testing.assert_close(sampler.priorities, priorities, equal_nan=True)
            shift_checked = True
        else:
            coin.step()
    assert shift_checked and coin.iterations >= 2
    assert coin.offset > 0.1
    written = sampler.priorities[: len(rb)]
    assert torch.isfinite(written).all() and not torch.equal(written, torch.ones(len(rb)))
    # docs/prioritized_replay.rst: refreshing every priority by hand after an iteration
    with torch.no_grad():
        for start in range(0, len(rb), 200):
            index = torch.arange(start, min(start + 200, len(rb)))
            batch = offset(rb.storage[index].clone())
            loss(batch)
            rb.update_priority(index, batch["td_error"].reshape(-1))
    expected = signed_td_errors(loss, qnet, offset(rb.storage[torch.arange(len(rb))].clone()))
    torch.testing.assert_close(sampler.priorities[: len(rb)], expected**2)


def test_prioritized_sampler_falls_back_with_one_warning(monkeypatch):
    monkeypatch.setattr(replay, "_AVAILABLE", (False, "RuntimeError: no trees"))
    monkeypatch.setattr(replay, "_WARNED", False)
    with pytest.warns(RuntimeWarning, match="C\\+\\+ extension.*no trees"):
        first = replay.prioritized_sampler(8, alpha=0.6, beta=0.4)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the second call warns no more
        second = replay.prioritized_sampler(8, alpha=0.6, beta=0.4, eps=1e-6)
    assert type(first) is TorchPrioritizedSampler and second.eps == 1e-6
    assert isinstance(first, PrioritizedSampler)  # update_tensordict_priority accepts it


def test_prioritized_sampler_is_torchrls_where_it_loads(monkeypatch):
    made = []

    class FakeTorchRL(PrioritizedSampler):
        def __init__(self, *args, **kwargs):  # no C++ trees needed for the check
            made.append((args, kwargs))

    monkeypatch.setattr(replay, "_AVAILABLE", (True, ""))
    monkeypatch.setattr(replay, "PrioritizedSampler", FakeTorchRL)
    sampler = replay.prioritized_sampler(8, alpha=0.6, beta=0.4)
    assert type(sampler) is FakeTorchRL and made == [((8, 0.6, 0.4), {})]


def test_availability_probe_matches_torchrl():
    ok, why = replay.torchrl_sampler_available()
    try:
        PrioritizedSampler(2, alpha=0.5, beta=0.5)
        built = True
    except RuntimeError:
        built = False
    assert ok is built and (why == "") is built
