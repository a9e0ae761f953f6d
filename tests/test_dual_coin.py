"""DualCOIN: observe/step, b_dual on a known network, bad statistics, resume, bad input."""

import copy
import inspect
import math

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded, Categorical, LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.modules import QValueActor

from torchrl_coin import DualCOIN, RewardOffset
from torchrl_coin.coin import (
    DispersionTrigger,
    DualBonus,
    OffsetGuard,
    OneShotTrigger,
    ReferenceBonus,
    ScheduleTrigger,
    TDErrorTrigger,
)


def episode_batch(returns, done=None, shape=None):
    """A collected batch in which episodes with the given returns end."""
    returns = torch.as_tensor(returns, dtype=torch.float32)
    n = returns.numel()
    done = torch.ones(n, dtype=torch.bool) if done is None else torch.as_tensor(done)
    td = TensorDict(
        {
            "observation": torch.randn(n, 2),
            "action": torch.nn.functional.one_hot(torch.randint(3, (n,)), 3),
            "next": {
                "observation": torch.randn(n, 2),
                "reward": torch.ones(n, 1),
                "done": done.reshape(n, 1),
                "terminated": done.reshape(n, 1).clone(),
                "episode_reward": returns.reshape(n, 1),
            },
        },
        batch_size=[n],
    )
    return td.reshape(shape) if shape is not None else td


def linear_qnet():
    """Q(s) = s @ W with a known W (2 state features, 3 actions)."""
    lin = torch.nn.Linear(2, 3, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[1.0, 0.0], [0.0, 2.0], [-1.0, 1.0]]))
    return QValueActor(lin, in_keys=["observation"], spec=OneHot(3))


def filled_buffer(states):
    rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=4)
    n = states.shape[0]
    td = episode_batch(torch.zeros(n), done=torch.zeros(n, dtype=torch.bool))
    td["observation"] = states
    rb.extend(td)
    return rb


def test_b_dual_from_known_network_equals_formula():
    states = torch.tensor([[1.0, 0.0], [0.0, 1.0], [2.0, -1.0], [0.5, 0.5]])
    qnet, rb = linear_qnet(), filled_buffer(states)
    offset = RewardOffset(terminal="plain")
    gamma, horizon, eps_b = 0.9, 20, 0.1
    coin = DualCOIN(
        offset,
        qnet,
        rb,
        gamma=gamma,
        bonus_rule=DualBonus(gamma, horizon, eps_b=eps_b),
        trigger=ScheduleTrigger(1),
        num_states=4096,
        start=eps_b,
    )
    q = states @ torch.tensor([[1.0, 0.0], [0.0, 2.0], [-1.0, 1.0]]).T
    gap = (q.max(-1).values - q.min(-1).values).max()
    expected = (1 - gamma) / (1 - gamma**horizon) * float(gap) + eps_b
    coin.observe(episode_batch([1.0]))
    b = coin.step()
    assert b == pytest.approx(expected, rel=1e-6)
    assert coin.offset == pytest.approx(eps_b + expected, rel=1e-6)  # starts at eps_b
    assert coin.iterations == 1


def test_reference_rule_from_known_network():
    states = torch.tensor([[1.0, 0.0], [0.0, 1.0], [2.0, -1.0]])
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        linear_qnet(),
        filled_buffer(states),
        gamma=0.99,
        bonus_rule="reference",
        trigger=ScheduleTrigger(1),
        num_states=4096,
        start=None,
    )
    q = states @ torch.tensor([[1.0, 0.0], [0.0, 2.0], [-1.0, 1.0]]).T
    coin.observe(episode_batch([1.0]))
    assert coin.step() == pytest.approx(0.1 * float(q.max() - q.min()) * 0.01 + 0.1, rel=1e-6)


def test_empty_buffer_and_nan_values_never_change_the_offset():
    offset = RewardOffset(terminal="plain")
    rb = ReplayBuffer(storage=LazyTensorStorage(10))
    coin = DualCOIN(
        offset,
        linear_qnet(),
        rb,
        gamma=0.9,
        trigger=ScheduleTrigger(1),
        bonus_rule="reference",
        start=None,
    )
    coin.observe(episode_batch([1.0]))
    assert coin.step() is None  # empty replay buffer: no S_eta
    assert coin.offset == pytest.approx(0.1)
    nan_net = QValueActor(
        TensorDictModule(
            lambda x: torch.full((x.shape[0], 3), float("nan")),
            in_keys=["observation"],
            out_keys=["action_value"],
        ),
        in_keys=["observation"],
        spec=OneHot(3),
    )
    coin2 = DualCOIN(
        offset,
        nan_net,
        filled_buffer(torch.randn(5, 2)),
        gamma=0.9,
        trigger=ScheduleTrigger(1),
        bonus_rule="reference",
        start=None,
    )
    coin2.observe(episode_batch([1.0]))
    assert coin2.step() is None
    assert coin2.offset == pytest.approx(0.1) and coin2.iterations == 0
    assert coin2.coin.skipped == 1


def test_observe_vectorised_batch_counts_every_episode_end():
    # 2 envs x 4 steps, three episodes end in this batch
    done = torch.tensor([[False, True, False, True], [False, False, True, False]])
    rets = torch.tensor([[0.0, 7.0, 0.0, 9.0], [0.0, 0.0, 8.0, 0.0]])
    batch = episode_batch(rets.reshape(-1), done=done.reshape(-1), shape=(2, 4))
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger=DispersionTrigger(window=3, min_episodes_between=3),
        start=None,
    )
    coin.observe(batch)
    assert coin.episodes == 3 and coin.frames == 8
    assert list(coin.trigger._returns) == [7.0, 9.0, 8.0]


def test_dispersion_trigger_end_to_end_on_batches():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )
    for _ in range(9):
        coin.observe(episode_batch([100.0]))
        assert coin.step() is None
    coin.observe(episode_batch([100.0]))
    assert coin.step() == 0.5
    assert coin.offset == pytest.approx(0.6)


def test_td_error_trigger_reads_loss_output():
    states = torch.randn(16, 2)
    trig = TDErrorTrigger(0.5, window=2, relative=True)
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        linear_qnet(),
        filled_buffer(states),
        gamma=0.9,
        bonus_rule=0.2,
        trigger=trig,
        start=None,
    )
    sample = filled_buffer(states).sample(8)
    sample["td_error"] = torch.full((8, 1), 1e-4)  # DQNLoss writes squared TD errors
    coin.observe_loss(sample)
    assert coin.step() is None  # window not full yet
    coin.observe_loss(sample)
    assert coin.step() == 0.2
    with pytest.raises(KeyError, match="td_error"):
        coin.observe_loss(filled_buffer(states).sample(4))


def test_max_offset_guard_cuts_the_last_bonus_and_stops():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.4,
        trigger=ScheduleTrigger(1),
        guard=OffsetGuard(max_offset=1.0),
        start=None,
    )
    bonuses = []
    for _ in range(5):
        coin.observe(episode_batch([1.0]))
        bonuses.append(coin.step())
    assert bonuses[:2] == [pytest.approx(0.4), pytest.approx(0.4)]
    assert bonuses[2] == pytest.approx(0.1, abs=1e-6)
    assert bonuses[3:] == [None, None]
    assert coin.offset == pytest.approx(1.0)


def _resumable_run(seed, **options):
    """60 batches whose episode returns settle and jump, and a maker of a controller with a
    dispersion trigger and the paper's bonus over a buffer of 50 states (``options``: more
    of its keywords)."""
    torch.manual_seed(seed)
    states = torch.randn(50, 2)
    stream = [
        episode_batch((100 + torch.randn(3) * (0.5 if i % 7 else 20)).tolist()) for i in range(60)
    ]

    def make():
        return DualCOIN(
            RewardOffset(terminal="closed-form", gamma=0.9),
            linear_qnet(),
            filled_buffer(states),
            gamma=0.9,
            num_states=8,
            trigger=DispersionTrigger(window=5, min_episodes_between=5),
            bonus_rule=DualBonus(0.9, 10),
            **options,
        )

    return stream, make


def test_state_dict_resumes_exactly():
    stream, make = _resumable_run(3, start=None)
    a = make()
    for batch in stream[:25]:
        a.observe(batch)
        a.step()
    saved = copy.deepcopy(a.state_dict())
    tail_a = []
    for batch in stream[25:]:
        a.observe(batch)
        tail_a.append(a.step())
    b = make()
    b.load_state_dict(saved)
    tail_b = []
    for batch in stream[25:]:
        b.observe(batch)
        tail_b.append(b.step())
    assert any(x is not None for x in tail_a)
    assert tail_a == tail_b
    assert a.offset == b.offset and a.iterations == b.iterations


def _flat_layout(state):
    """A controller's state as torchrl-coin 0.1.0 wrote it: counters, start flag, probe
    set, measurements and generator at the top level."""
    return {
        "offset": state["offset"],
        "coin": state["coin"],
        **state["signals"],  # frames, episodes, updates
        "scale": state["scale"],
        "initialised": True if state["start"] is None else state["start"]["ready"],
        "probe": state["meter"].get("probe"),
        "optimism": state["meter"]["optimism"],
        "next_check": state["meter"]["next_check"],
        "history": state["history"],
        "generator": state["values"]["generator"],
    }


def test_a_checkpoint_of_the_flat_layout_resumes_the_same_run():
    stream, make = _resumable_run(4)  # with the scaled start
    a = make()
    for batch in stream[:25]:
        a.observe(batch)
        a.observe_loss()
        a.step()
    assert a.iterations > 0 and a.initialised
    nested = copy.deepcopy(a.state_dict())
    runs = []
    for state in (nested, _flat_layout(copy.deepcopy(nested))):
        b = make()
        b.load_state_dict(state)
        assert (b.frames, b.episodes, b.updates) == (a.frames, a.episodes, a.updates)
        assert b.offset == a.offset and b.initialised and b.history == a.history
        tail = []
        for batch in stream[25:]:
            b.observe(batch)
            b.observe_loss()
            tail.append(b.step())
        runs.append((tail, b.offset, b.iterations, b.sample_states(4)["observation"]))
    assert runs[0][:3] == runs[1][:3] and torch.equal(runs[0][3], runs[1][3])
    assert any(x is not None for x in runs[0][0])


def test_a_flat_checkpoint_before_the_start_keeps_the_start_to_come():
    coin = DualCOIN(RewardOffset(terminal="plain"), None, None, gamma=0.9, bonus_rule=0.5,
                    trigger=DispersionTrigger(window=2))  # fmt: skip
    fresh = copy.deepcopy(coin.state_dict())
    flat = {**_flat_layout(fresh), "initialised": False, "frames": 5}
    coin.load_state_dict(flat)
    assert not coin.initialised and coin.frames == 5
    coin.load_state_dict({**flat, "initialised": True})
    assert coin.initialised


def test_metrics_are_floats_for_loggers():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )
    m = coin.metrics()
    # before any iteration or return there is no last bonus and no dispersion: left out, not NaN
    assert {"coin/offset", "coin/iterations"} <= m.keys()
    assert "coin/last_bonus" not in m and "coin/dispersion" not in m
    assert all(isinstance(v, float) and math.isfinite(v) for v in m.values())

    class Recorder:
        def __init__(self):
            self.rows = []

        def log_scalar(self, name, value, step=None):
            self.rows.append((name, value, step))

    rec = Recorder()
    coin.log(rec, step=7)
    assert ("coin/offset", pytest.approx(0.1), 7) in rec.rows


def test_initial_offset_never_overwrites_an_explicit_offset():
    off = RewardOffset(0.7, terminal="plain")
    with pytest.raises(ValueError, match="overwrite the RewardOffset's offset"):
        DualCOIN(off, None, None, gamma=0.9, bonus_rule=0.5, trigger="one-shot", start=0.0)
    assert float(off.offset) == pytest.approx(0.7)  # untouched by the failed construction
    DualCOIN(
        off, None, None, gamma=0.9, bonus_rule=0.5, trigger="one-shot", start=None
    )  # None keeps the user's offset
    assert float(off.offset) == pytest.approx(0.7)
    fresh = RewardOffset(terminal="plain")
    DualCOIN(fresh, None, None, gamma=0.9, bonus_rule=0.5, trigger="one-shot", start=0.3)
    assert float(fresh.offset) == pytest.approx(0.3)
    DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (lambda: dict(gamma=1.0), "gamma"),
        (lambda: dict(gamma=-0.5), "gamma"),
        (lambda: dict(bonus_rule=ReferenceBonus(0.9, eps_b=-0.1)), "eps_b"),
        (lambda: dict(trigger=DispersionTrigger(threshold=-1.0)), "threshold"),
        (lambda: dict(trigger=DispersionTrigger(window=1)), "window"),
        (lambda: dict(bonus_rule=DualBonus(0.9, horizon=0)), "horizon"),
        (lambda: dict(bonus_rule="paper"), "horizon"),
        (lambda: dict(trigger="whenever"), "unknown trigger"),
        (lambda: dict(start="median"), "start must be"),
        (lambda: dict(num_states=0), "num_states"),
    ],
)
def test_bad_arguments(kwargs, match):
    base = dict(gamma=0.9, trigger="one-shot", start=None, bonus_rule="reference")
    with pytest.raises(ValueError, match=match):
        base.update(kwargs())  # the parts raise where they are built, and so does DualCOIN
        DualCOIN(
            RewardOffset(terminal="plain"), linear_qnet(), filled_buffer(torch.randn(3, 2)), **base
        )


@pytest.mark.parametrize(
    "removed, spelling",
    [
        ("horizon", "DualBonus"),
        ("eps_b", "ReferenceBonus"),
        ("dispersion_threshold", r"DispersionTrigger\(threshold="),
        ("window", r"DispersionTrigger\(window="),
        ("min_episodes_between", r"DispersionTrigger\(min_episodes_between="),
        ("trigger_options", "trigger object"),
        ("bonus_fraction", r"StartBonus\(fraction="),
        ("initial_offset", "start=<the offset>"),
        ("initial_fraction", r"ScaledStart\(fraction="),
        ("scale_basis", r"ScaledStart\(scale_basis="),
        ("start_basis", r"ScaledStart\(basis="),
        ("start_floor", r"ScaledStart\(floor="),
        ("num_probe", r"ConvergedTrigger\(num_probe="),
    ],
)
def test_removed_keywords_raise_with_the_new_spelling(removed, spelling):
    offset = RewardOffset(terminal="plain")
    with pytest.raises(ValueError, match=rf"{removed}= was removed; .*{spelling}"):
        DualCOIN(offset, None, None, gamma=0.9, bonus_rule=0.5, start=None, **{removed: 1})
    assert float(offset.offset) == 0.0  # refused before anything was set
    loss, rb = dqn_parts()
    with pytest.raises(ValueError, match=rf"{removed}= was removed"):
        DualCOIN.from_loss(loss, rb, **{removed: 1})
    with pytest.raises(ValueError, match=rf"{removed}= was removed"):
        DualCOIN.reference(loss, rb, **{removed: 1})


def dqn_parts():
    from torchrl.objectives import DQNLoss

    loss = DQNLoss(linear_qnet(), action_space="one-hot", delay_value=True)
    loss.make_value_estimator(gamma=0.9)
    rb = filled_buffer(torch.randn(3, 2))
    rb.append_transform(RewardOffset(terminal="plain"))
    return loss, rb


def test_constructor_takes_at_most_twelve_parameters():
    params = inspect.signature(DualCOIN).parameters
    assert len(params) <= 12, list(params)
    assert all(p.kind is not inspect.Parameter.VAR_KEYWORD for p in params.values())
    assert list(params)[:4] == ["reward_offset", "value_network", "replay_buffer", "gamma"]


def test_non_discrete_action_spec_is_rejected():
    net = TensorDictModule(torch.nn.Linear(2, 1), in_keys=["observation"], out_keys=["action"])
    net.spec = Bounded(-1.0, 1.0, shape=(1,))
    with pytest.raises(ValueError, match="discrete"):
        DualCOIN(
            RewardOffset(terminal="plain"),
            net,
            filled_buffer(torch.randn(3, 2)),
            gamma=0.9,
            trigger="one-shot",
            bonus_rule="reference",
            start=None,
        )
    ok = QValueActor(torch.nn.Linear(2, 3), in_keys=["observation"], spec=Categorical(3))
    DualCOIN(
        RewardOffset(terminal="plain"),
        ok,
        filled_buffer(torch.randn(3, 2)),
        gamma=0.9,
        trigger="one-shot",
        bonus_rule="reference",
        start=None,
    )


def test_gamma_mismatch_with_offset_is_rejected():
    with pytest.raises(ValueError, match="differs"):
        DualCOIN(
            RewardOffset(terminal="closed-form", gamma=0.5),
            None,
            None,
            gamma=0.9,
            bonus_rule=0.1,
            trigger="one-shot",
            start=None,
        )


@pytest.mark.parametrize("missing", ["episode_reward", "done", "reward"])
def test_missing_keys_are_named(missing):
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )
    batch = episode_batch([1.0])
    del batch["next", missing]
    with pytest.raises(KeyError, match=missing):
        coin.observe(batch)
    assert coin.frames == 0  # nothing was counted


def test_missing_terminated_with_terminal_correction():
    coin = DualCOIN(
        RewardOffset(terminal="closed-form", gamma=0.9),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger="one-shot",
        start=None,
    )
    batch = episode_batch([1.0])
    del batch["next", "terminated"]
    with pytest.raises(KeyError, match="terminated"):
        coin.observe(batch)


def test_nan_reward_raises_naming_the_frame_and_keeps_state():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.5,
        trigger=OneShotTrigger(DispersionTrigger(window=2, min_episodes_between=2)),
        start=None,
    )
    coin.observe(episode_batch([5.0, 5.0, 5.0], done=[False, False, False]))
    batch = episode_batch([5.0, 5.0])
    batch["next", "reward"][1] = float("nan")
    before = copy.deepcopy(coin.state_dict())
    coin.observe(batch)  # no host read: the rewards are checked at the next fold
    with pytest.raises(ValueError, match=r"frame 4 .*Fix the env"):
        coin.step()  # the dispersion trigger reads the returns: the step folds first
    assert coin.trigger.state_dict() == before["coin"]["trigger"]
    assert coin.signals.pending_frames == 2  # the batch stays pending, nothing was handed over
    with pytest.raises(ValueError, match="frame 4"):
        coin.state_dict()  # still pending: every fold raises until a state is loaded
    coin.load_state_dict(before)
    assert coin.state_dict()["signals"] == before["signals"]


def test_max_offset_ratio_guard_follows_the_reward_scale():
    coin = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.4,
        trigger=ScheduleTrigger(1),
        guard=OffsetGuard(max_offset_ratio=1.0),
        start=None,
    )
    assert coin.offset_limit == 0.0  # no reward seen yet: nothing may be added
    batch = episode_batch([1.0])
    batch["next", "reward"][0] = -2.0  # max |r| = 2
    coin.observe(batch)
    assert coin.reward_scale == 2.0 and coin.offset_limit == 2.0
    bonuses = []
    for _ in range(6):
        coin.observe(episode_batch([1.0]))  # rewards of 1 do not lower the scale
        bonuses.append(coin.step())
    assert coin.offset == pytest.approx(2.0)
    assert bonuses[-1] is None
    assert sum(b for b in bonuses if b is not None) == pytest.approx(2.0 - 0.1, abs=1e-6)
    restored = DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        bonus_rule=0.4,
        trigger=ScheduleTrigger(1),
        guard=OffsetGuard(max_offset_ratio=1.0),
        start=None,
    )
    restored.load_state_dict(coin.state_dict())
    assert restored.offset_limit == 2.0


@pytest.mark.parametrize("trigger", ["dispersion", "one-shot"])
def test_a_start_sized_bonus_without_a_scaled_start_is_refused(trigger):
    """bonus_rule="start" is a share of the start offset, which only a scaled start sets:
    with start=None every bonus would be None and the run would never iterate."""
    from torchrl_coin.coin import ScheduleTrigger

    for trig in (trigger, ScheduleTrigger(2)):
        offset = RewardOffset(terminal="plain")
        with pytest.raises(ValueError, match=r"start=ScaledStart\(\)"):
            DualCOIN(offset, None, None, gamma=0.9, trigger=trig, start=None)
        assert float(offset.offset) == 0.0  # refused before anything was set
    # with a scaled start, or with a bonus that needs none, it builds
    DualCOIN(RewardOffset(terminal="plain"), None, None, gamma=0.9, trigger="dispersion")
    DualCOIN(
        RewardOffset(terminal="plain"),
        None,
        None,
        gamma=0.9,
        trigger="dispersion",
        bonus_rule=0.5,
        start=None,
    )
