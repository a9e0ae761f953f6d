"""Tests of the tabular half: QTable, q_learning_update, TabularCOIN."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.envs import StepCounter, TransformedEnv
from torchrl.modules import QValueModule

from torchrl_coin.coin.iteration import COINIteration, QTableTarget
from torchrl_coin.envs import BridgeEnv
from torchrl_coin.tabular import QTable, TabularCOIN, q_learning_update


def test_qtable_lookup_batched_and_greedy_policy():
    q = QTable(4, 3, copies=2)
    q.table[0, 2] = torch.tensor([0.0, 3.0, 1.0])
    q.table[1, 2] = torch.tensor([2.0, 0.0, 1.0])
    policy = TensorDictSequential(q, QValueModule(action_space="categorical"))
    td = policy(TensorDict({"state": torch.tensor([2, 2])}, [2]))
    assert td["action"].tolist() == [1, 0]
    assert torch.equal(td["action_value"], q.table[:, 2])
    # [copies, time] batches and [*, 1] states
    td = q(TensorDict({"state": torch.tensor([[2], [2]])}, [2]))
    assert td["action_value"].shape == (2, 3)
    td = q(TensorDict({"state": torch.full((2, 5), 2)}, [2, 5]))
    assert td["action_value"].shape == (2, 5, 3) and td["action_value"][0, 4, 1] == 3.0


def test_qtable_with_env_rollout_greedy():
    env = TransformedEnv(BridgeEnv(7, batch_size=3, seed=0), StepCounter(20))
    q = QTable(env.base_env.num_cells, 4, copies=3)
    q.table[:, :, 3] = 1.0  # always right
    policy = TensorDictSequential(q, QValueModule(spec=env.full_action_spec))
    roll = env.rollout(10, policy, break_when_any_done=True)
    assert roll["next", "reward"].sum(-2).squeeze(-1).tolist() == [30.0] * 3
    assert roll.shape == (3, 4)  # start column 2 -> goal column 6 in 4 steps


def test_qtable_state_dict_roundtrip_and_errors():
    q = QTable(3, 2, copies=2, init_value=5.0)
    q2 = QTable(3, 2, copies=2)
    q2.load_state_dict(q.state_dict())
    assert torch.equal(q2.table, torch.full((2, 3, 2), 5.0))
    with pytest.raises(ValueError, match="num_states"):
        QTable(0, 2)
    with pytest.raises(ValueError, match="init_value"):
        QTable(2, 2, init_value=float("inf"))
    with pytest.raises(ValueError, match="first dim must be 2"):
        q.lookup(torch.tensor([0, 1, 2]))
    with pytest.raises(KeyError, match="state"):
        q(TensorDict({"obs": torch.zeros(2)}, [2]))


def test_q_learning_update_equation_1():
    q = torch.zeros(3, 4, 2)
    q[:, 3] = torch.tensor([2.0, 6.0])
    q[2, 1, 0] = 1.0
    td = q_learning_update(
        q,
        state=torch.tensor([1, 1, 1]),
        action=torch.tensor([0, 1, 0]),
        reward=torch.tensor([1.0, -1.0, 0.0]),
        next_state=torch.tensor([3, 3, 3]),
        terminated=torch.tensor([False, False, True]),
        alpha=0.5,
        gamma=0.9,
    )
    assert torch.allclose(td, torch.tensor([1 + 0.9 * 6, -1 + 0.9 * 6, -1.0]))
    assert torch.allclose(q[:, 1], torch.tensor([[3.2, 0.0], [0.0, 2.2], [0.5, 0.0]]))
    # mask: copy 0 unchanged
    before = q.clone()
    q_learning_update(
        q,
        torch.tensor([1, 1, 1]),
        torch.tensor([0, 0, 0]),
        torch.ones(3),
        torch.tensor([3, 3, 3]),
        torch.zeros(3, dtype=torch.bool),
        0.5,
        0.9,
        mask=torch.tensor([False, True, True]),
    )
    assert torch.equal(q[0], before[0]) and not torch.equal(q[1], before[1])
    with pytest.raises(ValueError, match="alpha"):
        q_learning_update(q, 0, 0, 0.0, 0, False, alpha=0.0, gamma=0.9)
    with pytest.raises(ValueError, match="one entry per copy"):
        q_learning_update(q, torch.tensor([0]), 0, 0.0, 0, False, alpha=0.1, gamma=0.9)


def test_q_learning_converges_on_bridge_h7_right_path():
    """Q-learning with always-right actions learns Q*(start, right) = 30 gamma^3."""
    env = BridgeEnv(7, batch_size=2, seed=0)
    q = torch.zeros(2, env.num_cells, 4)
    s = env.reset_tensors()
    for _ in range(400):
        a = torch.full((2,), 3)
        s2, r, term = env.step_tensors(a)
        q_learning_update(q, s, a, r, s2, term, alpha=0.5, gamma=0.9)
        s = torch.where(term, env.reset_tensors(term), s2)
    assert torch.allclose(q[:, env.start_state, 3], torch.full((2,), 30 * 0.9**3), atol=1e-4)


def _hand_table():
    q = torch.zeros(2, 3, 2)
    q[0] = torch.tensor([[1.0, 4.0], [0.0, 0.5], [-9.0, 9.0]])  # state 2 gap 18, never visited
    q[1] = torch.tensor([[2.0, 2.0], [-1.0, 2.0], [0.0, 0.0]])
    return q


def test_tabular_coin_adds_exactly_b_to_every_entry():
    q = _hand_table()
    before = q.clone()
    coin = TabularCOIN(q, every_n_episodes=1, eps_b=0.1)
    coin.observe(torch.tensor([0, 0]))
    coin.observe(torch.tensor([1, 1]), done=torch.tensor([True, True]))
    bonus = coin.step()
    # by hand: copy 0: visited {0, 1}: gaps 3, 0.5 -> b = 3.1; copy 1: gaps 0, 3 -> b = 3.1
    assert torch.allclose(bonus, torch.tensor([3.1, 3.1]))
    assert torch.allclose(q - before, torch.full_like(q, 3.1))
    assert coin.iterations.tolist() == [1, 1]
    # states="all": copy 0 sees state 2's gap 18
    q = _hand_table()
    before = q.clone()
    coin = TabularCOIN(q, every_n_episodes=1, eps_b=0.1, states="all")
    coin.observe(torch.tensor([0, 0]), done=torch.tensor([True, False]))
    bonus = coin.step()
    assert bonus[0].item() == pytest.approx(18.1) and torch.isnan(bonus[1])
    assert torch.allclose(q[0] - before[0], torch.full((3, 2), 18.1))
    assert torch.equal(q[1], before[1])


def test_tabular_coin_uses_coin_iteration_and_qtable_target():
    q = QTable(3, 2, copies=2)
    coin = TabularCOIN(q, every_n_episodes=3)
    assert all(isinstance(c, COINIteration) for c in coin.coins)
    assert all(isinstance(c.target, QTableTarget) for c in coin.coins)
    # a view of a bigger table works: the bonus lands in the parent
    big = torch.zeros(5, 3, 2)
    coin = TabularCOIN(big[3:5], every_n_episodes=1)
    coin.observe(torch.tensor([0, 0]), done=torch.tensor([True, True]))
    coin.step()
    assert big[:3].abs().sum() == 0 and torch.allclose(big[3:], torch.full((2, 3, 2), 0.1))


def test_every_n_schedule_per_copy():
    q = torch.zeros(2, 2, 2)
    coin = TabularCOIN(q, every_n_episodes=3, eps_b=0.5)
    fired = []
    for ep in range(7):
        done = torch.tensor([True, ep % 2 == 0])  # copy 1 ends an episode every other step
        coin.observe(torch.tensor([0, 0]), done=done)
        fired.append((~torch.isnan(coin.step())).tolist())
    # copy 0: episodes 3 and 6; copy 1: episodes at steps 0,2,4,6 -> its 3rd at step 4
    assert [f[0] for f in fired] == [False, False, True, False, False, True, False]
    assert [f[1] for f in fired] == [False, False, False, False, True, False, False]
    assert coin.iterations.tolist() == [2, 1]
    assert coin.episodes.tolist() == [7, 4]


def test_td_trigger_fires_when_errors_small_not_when_large():
    q = torch.zeros(2, 2, 2)
    coin = TabularCOIN(q, td_threshold=0.5, td_window=2)
    # episode 1: copy 0 small errors, copy 1 large
    coin.observe(torch.tensor([0, 0]), td_error=torch.tensor([0.1, -3.0]))
    coin.observe(
        torch.tensor([1, 1]), td_error=torch.tensor([-0.2, 0.1]), done=torch.tensor([True, True])
    )
    assert torch.isnan(coin.step()).all()  # window of 2 episodes not full
    # episode 2: both small
    coin.observe(
        torch.tensor([0, 0]), td_error=torch.tensor([0.3, 0.2]), done=torch.tensor([True, True])
    )
    b = coin.step()
    assert not torch.isnan(b[0]) and torch.isnan(b[1])  # copy 1's window max is 3.0
    # copy 1: one more small episode pushes the large one out of the window
    coin.observe(
        torch.tensor([0, 0]), td_error=torch.tensor([9.0, 0.4]), done=torch.tensor([True, True])
    )
    b = coin.step()
    assert torch.isnan(b[0]) and not torch.isnan(b[1])  # copy 0 just fired: window restarts
    assert coin.iterations.tolist() == [1, 1]
    with pytest.raises(ValueError, match="td_error"):
        coin.observe(torch.tensor([0, 0]))


def test_tabular_coin_bad_args():
    q = torch.zeros(2, 2, 2)
    with pytest.raises(ValueError, match="exactly one trigger"):
        TabularCOIN(q)
    with pytest.raises(ValueError, match="exactly one trigger"):
        TabularCOIN(q, every_n_episodes=2, td_threshold=0.1)
    with pytest.raises(ValueError, match="every"):
        TabularCOIN(q, every_n_episodes=0)
    with pytest.raises(ValueError, match="eps_b"):
        TabularCOIN(q, every_n_episodes=2, eps_b=-1.0)
    with pytest.raises(ValueError, match="states"):
        TabularCOIN(q, every_n_episodes=2, states="some")
    with pytest.raises(ValueError, match="QTable or a tensor"):
        TabularCOIN([[0.0]], every_n_episodes=2)
    coin = TabularCOIN(q, every_n_episodes=2)
    with pytest.raises(ValueError, match="one state per copy"):
        coin.observe(torch.tensor([0, 0, 1]))


def test_tabular_coin_state_dict_roundtrip_and_no_visit_counts():
    q = torch.zeros(2, 5, 4)
    coin = TabularCOIN(q, every_n_episodes=2)
    for s in ([0, 1], [2, 1], [3, 1]):
        coin.observe(torch.tensor(s), done=torch.tensor([True, False]))
        coin.step()
    sd = coin.state_dict()
    # Table 1, "no visitation tracking": nothing of shape [.., num_states, num_actions]
    tensors = []

    def walk(x):
        if isinstance(x, torch.Tensor):
            tensors.append(x)
        elif isinstance(x, dict):
            for v in x.values():
                walk(v)
        elif isinstance(x, (list, tuple)):
            for v in x:
                walk(v)

    walk(sd)
    assert all(tuple(t.shape[-2:]) != (5, 4) for t in tensors)
    assert sd["visited"].dtype == torch.bool and sd["visited"].shape == (2, 5)
    assert sd["visited"][0].tolist() == [True, False, True, True, False]
    coin2 = TabularCOIN(torch.zeros(2, 5, 4), every_n_episodes=2)
    coin2.load_state_dict(sd)
    assert coin2.iterations.tolist() == [1, 0]
    assert torch.equal(coin2.visited, coin.visited)
    assert coin2.coins[0].trigger.count == coin.coins[0].trigger.count == 1
    # both continue identically
    for c in (coin, coin2):
        c.observe(torch.tensor([0, 0]), done=torch.tensor([True, True]))
    assert torch.allclose(coin.step(), coin2.step(), equal_nan=True)
    with pytest.raises(ValueError, match="copies"):
        TabularCOIN(torch.zeros(3, 5, 4), every_n_episodes=2).load_state_dict(sd)


def test_tabular_coin_observe_tensordict():
    q = QTable(3, 2, copies=2)
    coin = TabularCOIN(q, every_n_episodes=1)
    td = TensorDict(
        {"state": torch.tensor([1, 2]), "next": {"done": torch.tensor([[True], [False]])}}, [2]
    )
    coin.observe(td)
    assert coin.visited.tolist() == [[False, True, False], [False, False, True]]
    assert coin.step()[0].item() == pytest.approx(0.1)
    assert torch.allclose(q.table[0], torch.full((3, 2), 0.1))
