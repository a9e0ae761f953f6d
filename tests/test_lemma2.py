"""Lemma 2 numerically on small tabular MDPs, with the offset applied by RewardOffset.

Q-learning with well-behaved step sizes converges to the fixed point of the
Bellman optimality operator, so the tests compare fixed points computed by
Q-value iteration on rewards produced by ``RewardOffset`` (replay-buffer path).
"""

import torch
from tensordict import TensorDict

from torchrl_coin import RewardOffset


def shifted_rewards(R, terminal, offset):
    """Runs the (s, a, s') reward table through RewardOffset like a replay-buffer batch."""
    S, A, S2 = R.shape
    term = terminal.view(1, 1, S2).expand(S, A, S2).reshape(-1, 1)
    td = TensorDict(
        {"next": {"reward": R.reshape(-1, 1), "terminated": term}}, batch_size=[S * A * S2]
    )
    return offset(td)["next", "reward"].reshape(S, A, S2)


def q_iteration(P, R, terminal, gamma, iters=3000):
    """Q(s, a) = sum_s' P(s'|s,a) [R(s,a,s') + gamma * (1 - terminal(s')) * max_a' Q(s', a')]."""
    Q = torch.zeros(P.shape[0], P.shape[1], dtype=torch.float64)
    cont = (~terminal).double()
    for _ in range(iters):
        V = Q.max(-1).values * cont
        Q = (P * (R + gamma * V.view(1, 1, -1))).sum(-1)
    return Q


def test_continuing_task_values_shift_by_b_over_one_minus_gamma():
    gen = torch.Generator().manual_seed(0)
    S, A, gamma, b = 5, 3, 0.9, 0.7
    P = torch.rand(S, A, S, generator=gen, dtype=torch.float64)
    P /= P.sum(-1, keepdim=True)
    R = torch.randn(S, A, S, generator=gen, dtype=torch.float64)
    no_terminal = torch.zeros(S, dtype=torch.bool)
    Q = q_iteration(P, R, no_terminal, gamma)
    Rb = shifted_rewards(R, no_terminal, RewardOffset(b, terminal="plain")).double()
    Qb = q_iteration(P, Rb, no_terminal, gamma)
    torch.testing.assert_close(Qb, Q - b / (1 - gamma), rtol=0, atol=1e-5)
    assert torch.equal(Qb.argmax(-1), Q.argmax(-1))


def episodic_mdp():
    """State 0: action 0 ends the episode (reward 0), action 1 stays with reward 0.1.

    Without an offset staying is optimal (0.1 / (1 - 0.9) = 1 > 0). Subtracting
    B = 0.5 per step makes staying worth (0.1 - 0.5) / 0.1 = -4 and quitting -0.5:
    the plain offset makes "end the episode" the greedy choice.
    """
    P = torch.zeros(2, 2, 2, dtype=torch.float64)
    P[0, 0, 1] = 1.0  # quit -> terminal state 1
    P[0, 1, 0] = 1.0  # stay
    P[1, :, 1] = 1.0  # terminal (never bootstrapped)
    R = torch.zeros(2, 2, 2, dtype=torch.float64)
    R[0, 1, 0] = 0.1
    terminal = torch.tensor([False, True])
    return P, R, terminal


def test_terminal_correction_keeps_the_exact_shift_and_the_policy():
    P, R, terminal = episodic_mdp()
    gamma, b = 0.9, 0.5
    Q = q_iteration(P, R, terminal, gamma)
    assert Q[0].argmax() == 1
    offset = RewardOffset(b, terminal="closed-form", gamma=gamma)
    Qb = q_iteration(P, shifted_rewards(R, terminal, offset).double(), terminal, gamma)
    torch.testing.assert_close(Qb[0], Q[0] - b / (1 - gamma), rtol=0, atol=1e-6)
    assert Qb[0].argmax() == 1


def test_plain_offset_changes_the_greedy_policy_on_episodic_task():
    P, R, terminal = episodic_mdp()
    gamma, b = 0.9, 0.5
    Q = q_iteration(P, R, terminal, gamma)
    Qb = q_iteration(
        P, shifted_rewards(R, terminal, RewardOffset(b, terminal="plain")).double(), terminal, gamma
    )
    assert Q[0].argmax() == 1 and Qb[0].argmax() == 0
    shift = Q[0] - Qb[0]
    assert not torch.allclose(shift, torch.full_like(shift, b / (1 - gamma)))


def test_sampled_q_learning_converges_to_shifted_values():
    """Equation 1 itself (sampled transitions, decaying step size) on the continuing MDP."""
    gen = torch.Generator().manual_seed(1)
    S, A, gamma, b = 3, 2, 0.5, 1.0
    P = torch.rand(S, A, S, generator=gen, dtype=torch.float64)
    P /= P.sum(-1, keepdim=True)
    R = torch.randn(S, A, S, generator=gen, dtype=torch.float64)
    offset = RewardOffset(b, terminal="plain")
    Q = torch.zeros(S, A, dtype=torch.float64)
    visits = torch.zeros(S, A, dtype=torch.float64)
    no_terminal = torch.zeros(S, dtype=torch.bool)
    Rb = shifted_rewards(R, no_terminal, offset).double()
    for _ in range(20000):  # synchronous sampled updates of every (s, a)
        s2 = torch.multinomial(P.reshape(S * A, S).float(), 1, generator=gen).reshape(S, A)
        r = Rb.gather(-1, s2.unsqueeze(-1)).squeeze(-1)
        visits += 1
        alpha = 1.0 / visits**0.7
        Q += alpha * (r + gamma * Q.max(-1).values[s2] - Q)
    Q_exact = q_iteration(P, R, no_terminal, gamma) - b / (1 - gamma)
    torch.testing.assert_close(Q, Q_exact, rtol=0, atol=0.05)
