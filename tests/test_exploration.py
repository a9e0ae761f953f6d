"""Tests of the exploration baselines: Boltzmann, UCB1, count bonus, optimistic init, e-greedy."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.data import Categorical, OneHot, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule, QValueModule

from torchrl_coin.exploration import (
    BoltzmannModule,
    CountBonus,
    UCBModule,
    boltzmann_action,
    egreedy_action,
    optimistic_q_table,
    ucb_action,
)
from torchrl_coin.tabular import QTable


def _policy(q_row, explorer, n=1, spec=None):
    q = QTable(1, len(q_row))
    q.table[0] = torch.tensor(q_row)
    qv = QValueModule(spec=spec) if spec is not None else QValueModule(action_space="categorical")
    return TensorDictSequential(q, qv, explorer), TensorDict(
        {"state": torch.zeros(n, dtype=torch.long)}, [n]
    )


def test_boltzmann_matches_softmax_statistically():
    n = 40000
    qv = [0.0, 1.0, 2.0, -1.0]
    gen = torch.Generator().manual_seed(1)
    policy, td = _policy(
        qv, BoltzmannModule(Categorical(4), temperature_init=0.5, generator=gen), n
    )
    a = policy(td)["action"]
    freq = torch.bincount(a, minlength=4).double() / n
    p = torch.softmax(torch.tensor(qv, dtype=torch.float64) / 0.5, 0)
    tol = 4 * torch.sqrt(p * (1 - p) / n) + 1e-4
    assert ((freq - p).abs() < tol).all(), (freq, p)


def test_boltzmann_deterministic_is_greedy_and_onehot_spec():
    spec = OneHot(3)
    policy, td = _policy([0.0, 5.0, 4.9], BoltzmannModule(spec), 50, spec=spec)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = policy(td)["action"]
    assert out.shape == (50, 3) and (out.long().argmax(-1) == 1).all()
    out = policy(td.clone())["action"]  # RANDOM/unset: samples, one-hot format
    assert out.shape == (50, 3) and torch.equal(out.sum(-1), torch.ones(50, dtype=out.dtype))
    assert (out.long().argmax(-1) == 2).any()


def test_boltzmann_annealing_closed_form_and_state_dict():
    m = BoltzmannModule(None, temperature_init=2.0, temperature_end=0.5, annealing_num_steps=100)
    m.step(40)
    assert m.temperature.item() == pytest.approx(2.0 - 1.5 * 0.4)
    m.step(10**9)
    assert m.temperature.item() == pytest.approx(0.5)
    m2 = BoltzmannModule(None, temperature_init=2.0, temperature_end=0.5, annealing_num_steps=100)
    m2.load_state_dict(m.state_dict())
    assert m2.temperature.item() == pytest.approx(0.5) and int(m2.frames) == 10**9 + 40
    for kwargs in (
        {"temperature_init": 0.0},
        {"temperature_end": -1.0},
        {"annealing_num_steps": 0},
        {"temperature_init": float("nan")},
    ):
        with pytest.raises(ValueError, match="BoltzmannModule"):
            BoltzmannModule(None, **kwargs)
    with pytest.raises(ValueError, match="Categorical or OneHot"):
        BoltzmannModule(Unbounded(3))
    with pytest.raises(ValueError, match="frames"):
        m.step(-1)


def test_boltzmann_action_per_row_temperature():
    g = torch.Generator().manual_seed(0)
    q = torch.tensor([[0.0, 1.0]]).expand(20000, 2)
    t = torch.cat([torch.full((10000,), 1e-3), torch.full((10000,), 1e3)])
    a = boltzmann_action(q, t, generator=g)
    assert (a[:10000] == 1).all()
    assert abs(a[10000:].float().mean().item() - 0.5) < 0.02


def test_ucb_untried_first_then_highest_bonus():
    q = torch.tensor([[1.0, 0.9, 0.0]])
    assert ucb_action(q, torch.tensor([[5, 5, 0]]), 10, 1.0).item() == 2
    assert ucb_action(q, torch.tensor([[0, 0, 1]]), 10, 1.0).item() == 0  # lowest untried
    # all tried: N = (100, 1, 100), n = 201: action 1's bonus sqrt(ln 201) = 2.30
    assert ucb_action(q, torch.tensor([[100, 1, 100]]), 201, 1.0).item() == 1
    # c_p = 0: greedy
    assert ucb_action(q, torch.tensor([[100, 1, 100]]), 201, 0.0).item() == 0
    # hand computation of the scores
    n, counts = 50, torch.tensor([[40, 20, 2]])
    scores = q + 2.0 * torch.sqrt(math.log(n) / counts.float())
    assert ucb_action(q, counts, n, 2.0).item() == scores.argmax().item() == 2


def test_ucb_module_counts_and_deterministic():
    ucb = UCBModule(Categorical(3), 2, 3, c_p=1.0)
    policy, td = _policy([0.0, 2.0, 1.0], ucb, 1)
    acts = [policy(td.clone())["action"].item() for _ in range(5)]
    assert acts[:3] == [0, 1, 2]  # untried first, lowest index first
    # step 4: n = 4, all N = 1: scores 0+1.18, 2+1.18, 1+1.18 -> 1; step 5: 1 has N=2
    assert acts[3] == 1
    assert ucb.counts[0].tolist() == [1, 3, 1] or ucb.counts[0].tolist() == [1, 2, 2]
    assert int(ucb.total) == 5
    before = ucb.counts.clone()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = policy(td.clone())["action"].item()
    assert a == 1 and torch.equal(ucb.counts, before) and int(ucb.total) == 5
    sd = ucb.state_dict()
    ucb2 = UCBModule(Categorical(3), 2, 3, c_p=1.0)
    ucb2.load_state_dict(sd)
    assert torch.equal(ucb2.counts, ucb.counts) and int(ucb2.total) == 5


def test_ucb_module_copies():
    ucb = UCBModule(None, 2, 2, c_p=1.0, copies=2)
    q = torch.tensor([[0.0, 1.0], [0.0, 1.0]])
    td = TensorDict({"action_value": q, "state": torch.tensor([0, 1])}, [2])
    ucb(td)
    ucb(td)
    assert ucb.counts.tolist() == [[[1, 1], [0, 0]], [[0, 0], [1, 1]]]
    assert ucb.total.tolist() == [2, 2]
    with pytest.raises(ValueError, match="first dim must be 2"):
        ucb.select(q[:1], torch.tensor([0]))
    for kwargs in ({"c_p": -1.0}, {"copies": 0}):
        with pytest.raises(ValueError, match="UCBModule"):
            UCBModule(None, 2, 2, **kwargs)
    with pytest.raises(ValueError, match="integer index"):
        UCBModule(None, 2, 2)(TensorDict({"action_value": q, "state": torch.zeros(2)}, [2]))
    with pytest.raises(KeyError, match="state"):
        UCBModule(None, 2, 2)(TensorDict({"action_value": q}, [2]))


def test_count_bonus_values_and_copies():
    cb = CountBonus(3, 2, beta=2.0, copies=2)
    b1 = cb.bonus(torch.tensor([0, 0]), torch.tensor([1, 1]))
    b2 = cb.bonus(torch.tensor([0, 1]), torch.tensor([1, 1]))
    assert torch.allclose(b1, torch.tensor([2.0, 2.0]))
    assert torch.allclose(b2, torch.tensor([2.0 / math.sqrt(2), 2.0]))
    assert cb.counts[0, 0].tolist() == [0, 2] and cb.counts[1, 1].tolist() == [0, 1]
    # one-hot actions and a separate out_key
    cb = CountBonus(2, 2, beta=1.0, out_key=("next", "total_reward"))
    td = TensorDict(
        {
            "state": torch.tensor([1]),
            "action": torch.tensor([[0, 1]]),
            "next": {"reward": torch.tensor([[3.0]])},
        },
        [1],
    )
    cb(td)
    assert td["next", "total_reward"].item() == pytest.approx(4.0)
    assert td["next", "reward"].item() == 3.0 and cb.counts.tolist() == [[0, 0], [0, 1]]
    with pytest.raises(ValueError, match="beta"):
        CountBonus(2, 2, beta=-1.0)


def test_curious_egreedy_composes_with_torchrl_egreedy():
    spec = Categorical(3)
    policy, td = _policy([0.0, 1.0, 0.0], EGreedyModule(spec, eps_init=0.0, eps_end=0.0), 4)
    assert policy(td)["action"].tolist() == [1, 1, 1, 1]


def test_egreedy_action_rate_and_greedy():
    g = torch.Generator().manual_seed(0)
    q = torch.tensor([[0.0, 3.0, 1.0, 2.0]]).expand(40000, 4)
    a = egreedy_action(q, 0.2, generator=g)
    non_greedy = (a != 1).float().mean().item()
    assert abs(non_greedy - 0.2 * 0.75) < 0.01
    assert (egreedy_action(q, 0.0) == 1).all()
    eps = torch.zeros(40000)
    eps[:20000] = 1.0
    a = egreedy_action(q, eps, generator=g)
    assert (a[20000:] == 1).all() and abs((a[:20000] == 1).float().mean().item() - 0.25) < 0.015


def test_optimistic_q_table():
    q = optimistic_q_table(5, 4, 30.0, copies=2)
    assert isinstance(q, QTable) and torch.equal(q.table, torch.full((2, 5, 4), 30.0))
    with pytest.raises(ValueError, match="finite"):
        optimistic_q_table(5, 4, float("nan"))
