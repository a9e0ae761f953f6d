"""The sample-time offset gives the targets of the reference code's retroactive buffer rewrite.

The authors' code stores a COIN reward per transition: ``r - B`` at insertion,
and at every COIN iteration it lowers the COIN reward of every stored
transition by the new bonus. We store raw rewards and subtract the current
``B`` at sample time. Over any sequence of extends and iterations both give the
same rewards, hence the same TD targets of TorchRL's ``DQNLoss``.
"""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss

from torchrl_coin import RewardOffset


def random_transitions(n, gen):
    term = torch.rand(n, 1, generator=gen) < 0.1
    return TensorDict(
        {
            "observation": torch.randn(n, 4, generator=gen),
            "action": torch.nn.functional.one_hot(torch.randint(2, (n,), generator=gen), 2),
            "next": {
                "observation": torch.randn(n, 4, generator=gen),
                "reward": torch.randn(n, 1, generator=gen),
                "terminated": term,
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
                "done": term.clone(),
            },
        },
        batch_size=[n],
    )


class RetroactiveBuffer:
    """The reference's semantics: a stored COIN reward, rewritten at every iteration."""

    def __init__(self, gamma=None):
        self.data = []
        self.coin_rewards = []
        self.offset = 0.0
        self.gamma = gamma

    def _shift(self, b, term):
        extra = 0.0 if self.gamma is None else self.gamma / (1 - self.gamma)
        return b * (1 + term.float() * extra)

    def extend(self, td):
        self.data.append(td.clone())
        self.coin_rewards.append(
            td["next", "reward"] - self._shift(self.offset, td["next", "terminated"])
        )

    def iterate(self, b):
        self.offset += b
        for i, td in enumerate(self.data):
            self.coin_rewards[i] = self.coin_rewards[i] - self._shift(b, td["next", "terminated"])

    def all(self):
        out = torch.cat(self.data)
        out["next", "reward"] = torch.cat(self.coin_rewards)
        return out


@pytest.mark.parametrize("terminal_correction", [False, True])
def test_sample_time_offset_equals_retroactive_rewrite(terminal_correction):
    gamma = 0.99
    gen = torch.Generator().manual_seed(0)
    qnet = QValueActor(MLP(out_features=2, num_cells=[16]), in_keys=["observation"], spec=OneHot(2))
    qnet(random_transitions(1, gen))  # materialise the lazy layers
    loss = DQNLoss(qnet, action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=gamma)

    offset = RewardOffset(
        0.1,
        terminal="closed-form" if terminal_correction else "plain",
        gamma=gamma if terminal_correction else None,
    )
    rb = ReplayBuffer(storage=LazyTensorStorage(1000), transform=offset)
    ref = RetroactiveBuffer(gamma if terminal_correction else None)
    ref.offset = 0.1  # both start at eps_b
    schedule = [
        ("extend", 30),
        ("iterate", 0.37),
        ("extend", 10),
        ("extend", 25),
        ("iterate", 1.25),
        ("iterate", 0.05),
        ("extend", 40),
        ("iterate", 2.0),
    ]
    for op, arg in schedule:
        if op == "extend":
            td = random_transitions(arg, gen)
            rb.extend(td)
            ref.extend(td)
        else:
            offset.offset.add_(arg)
            ref.iterate(arg)
        n = len(rb)
        ours = offset(rb.storage[torch.arange(n)].clone())  # what rb.sample gives, for every index
        theirs = ref.all()
        torch.testing.assert_close(
            ours["next", "reward"], theirs["next", "reward"], rtol=1e-6, atol=1e-5
        )
        with torch.no_grad():
            t_ours = loss.value_estimator.value_estimate(
                ours.clone(), target_params=loss.target_value_network_params
            )
            t_theirs = loss.value_estimator.value_estimate(
                theirs.clone(), target_params=loss.target_value_network_params
            )
        torch.testing.assert_close(t_ours, t_theirs, rtol=1e-6, atol=1e-5)
    # and the sampled path applies exactly this
    sample, info = rb.sample(64, return_info=True)
    full = offset(rb.storage[torch.arange(len(rb))].clone())
    torch.testing.assert_close(sample["next", "reward"], full["next", "reward"][info["index"]])
