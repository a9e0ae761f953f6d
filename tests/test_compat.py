"""The TorchRL internals ``torchrl_coin._compat`` reads: each still exists and means the same.

A failure here names the internal that a TorchRL (or torch) release renamed, removed or
changed: update the one function in ``torchrl_coin/_compat.py`` that uses it.
"""

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, OneHot, ReplayBuffer
from torchrl.envs import MultiStepTransform
from torchrl.modules import MLP, QValueActor
from torchrl.objectives import DQNLoss, SoftUpdate

from torchrl_coin import _compat
from torchrl_coin.training import make_env


def _frames(n: int, start: int = 0) -> TensorDict:
    x = torch.arange(start, start + n, dtype=torch.float32).unsqueeze(-1)
    return TensorDict(
        {
            "x": x,
            "next": {
                "x": x + 1,
                "reward": torch.ones(n, 1),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        batch_size=[n],
    )


def test_writer_cursor_reads_and_sets_the_round_robin_position():
    rb = ReplayBuffer(storage=LazyTensorStorage(4))
    rb.extend(_frames(3))
    assert _compat.writer_cursor(rb) == 3, (
        "TorchRL's RoundRobinWriter.state_dict() no longer has its cursor at '_cursor'"
    )
    rb.extend(_frames(2, start=3))  # wraps around: positions 3, 0
    assert _compat.writer_cursor(rb) == 1
    _compat.set_writer_cursor(rb, 2)
    rb.extend(_frames(1, start=100))
    assert float(rb.storage[2]["x"]) == 100.0, (
        "RoundRobinWriter.load_state_dict({'_cursor': i}) no longer sets the next write position"
    )


def test_multistep_window_is_the_pending_steps_of_the_transform():
    t = MultiStepTransform(n_steps=3, gamma=0.9)
    assert _compat.multistep_window(t) is None, (
        "MultiStepTransform no longer starts with _buffer = None"
    )
    rb = ReplayBuffer(storage=LazyTensorStorage(10), transform=t)
    rb.extend(_frames(5))
    window = _compat.multistep_window(t)
    assert isinstance(window, TensorDict) and window.shape == (3,), (
        "MultiStepTransform._buffer no longer holds the last n_steps frames between extends"
    )
    assert window["x"].reshape(-1).tolist() == [2.0, 3.0, 4.0]
    _compat.set_multistep_window(t, None)
    assert _compat.multistep_window(t) is None


def test_private_key_filter_switch_exists_on_the_collector():
    env = make_env("CartPole-v1", 0)
    collector = Collector(env, None, frames_per_batch=2, total_frames=2)
    try:
        assert getattr(collector, "_exclude_private_keys", None) is True, (
            "TorchRL's Collector no longer has the _exclude_private_keys switch (the fast "
            "path's skip_private_key_filter then does nothing: a speed loss, not an error)"
        )
        assert _compat.disable_private_key_filter(collector)
        assert collector._exclude_private_keys is False
        batch = next(iter(collector))
        assert batch.numel() == 2
    finally:
        collector.shutdown()


def _dqn_loss(spec=None):
    spec = spec or OneHot(2)
    actor = QValueActor(MLP(in_features=1, out_features=2, num_cells=[4]), in_keys=["x"], spec=spec)
    loss = DQNLoss(actor, action_space=spec, delay_value=True)
    loss.make_value_estimator(gamma=0.9)
    return loss


def test_reduce_loss_is_the_loss_modules_own_reduction():
    loss = _dqn_loss()
    assert callable(getattr(loss, "_reduce_loss", None)), (
        "TorchRL's LossModule no longer has _reduce_loss: update torchrl_coin._compat.reduce_loss"
    )
    per_sample = torch.tensor([1.0, 2.0, 6.0])
    td = TensorDict({}, batch_size=[3])
    assert float(_compat.reduce_loss(loss, per_sample, td, None)) == pytest.approx(3.0), (
        "LossModule._reduce_loss no longer reduces with the loss's reduction ('mean')"
    )
    weights = torch.tensor([1.0, 1.0, 2.0])
    # the importance-weighted mean sum(w * l) / sum(w)
    assert float(_compat.reduce_loss(loss, per_sample, td, weights)) == pytest.approx(15.0 / 4), (
        "LossModule._reduce_loss(weights=...) no longer takes the weighted mean"
    )


def test_soft_update_keys_name_the_loss_tensors_it_moves():
    loss = _dqn_loss()
    updater = SoftUpdate(loss, tau=0.1)
    assert hasattr(updater, "_sources"), (
        "TorchRL's SoftUpdate no longer keeps its source tensors at _sources: update "
        "torchrl_coin._compat.soft_update_keys"
    )
    keys = _compat.soft_update_keys(updater)
    online = list(loss.value_network_params.values(True, True))
    target = list(loss.target_value_network_params.values(True, True))
    assert len(keys) == len(online) == 4
    for src, dst, key in keys:
        assert (src, dst) == ("value_network_params", "target_value_network_params")
        assert any(getattr(loss, src).get(key) is t for t in online)
        assert any(getattr(loss, dst).get(key) is t for t in target)


def test_storage_internals_of_the_leafwise_storage():
    storage = LazyTensorStorage(4)
    assert _compat.storage_data(storage) is None
    storage.set(torch.arange(2), _frames(2))
    data = _compat.storage_data(storage)
    assert isinstance(data, TensorDict) and data.shape == (4,), (
        "LazyTensorStorage no longer keeps its data as one tensordict at _storage"
    )
    assert not _compat.storage_filters_keys(storage), (
        "LazyTensorStorage no longer has _storage_keys None without a key filter"
    )
    before = len(storage)
    _compat.storage_bookkeeping(storage, torch.arange(2, 4), _frames(2), set_cursor=True)
    assert len(storage) == before + 2, (
        "LazyTensorStorage._get_new_len no longer records the filled length"
    )


@pytest.mark.parametrize(
    "owner, names, user",
    [
        (
            LazyTensorStorage,
            ("_set_last_cursor", "_get_new_len", "_bump_mutation_revision"),
            "LeafwiseTensorStorage.set",
        ),
    ],
    ids=["storage"],
)
def test_internals_the_fast_subclasses_inherit_still_exist(owner, names, user):
    missing = [n for n in names if not hasattr(owner, n)]
    assert not missing, f"TorchRL's {owner.__name__} lost {missing}, which {user} uses"


def test_built_value_estimator_is_none_until_made_and_holds_gamma():
    qnet = QValueActor(
        MLP(in_features=3, out_features=2, num_cells=[4]), in_keys=["x"], spec=OneHot(2)
    )
    loss = DQNLoss(qnet, action_space="one-hot")
    assert _compat.built_value_estimator(loss) is None, (
        "DQNLoss._value_estimator is no longer None before make_value_estimator(): update "
        "torchrl_coin._compat.built_value_estimator"
    )
    loss.make_value_estimator(gamma=0.9)
    estimator = _compat.built_value_estimator(loss)
    assert estimator is not None and float(estimator.gamma) == pytest.approx(0.9), (
        "DQNLoss._value_estimator no longer holds the estimator made by "
        "make_value_estimator(gamma=...): update torchrl_coin._compat.built_value_estimator"
    )


def test_has_forward_hooks_sees_a_module_hook_and_a_global_hook():
    module = torch.nn.Identity()
    assert not _compat.has_forward_hooks(module), (
        "torch.nn.Module._forward_hooks / _forward_pre_hooks or the module-level "
        "_global_forward_hooks registries changed: update _compat.has_forward_hooks"
    )
    handle = module.register_forward_hook(lambda m, i, o: o)
    assert _compat.has_forward_hooks(module)
    handle.remove()
    handle = torch.nn.modules.module.register_module_forward_pre_hook(lambda m, i: None)
    try:
        assert _compat.has_forward_hooks(module)
    finally:
        handle.remove()
    assert not _compat.has_forward_hooks(module)


def test_replace_entry_checks_as_set_does():
    td = _frames(3)
    nxt = td.get("next")
    shifted = nxt.get("reward") - 1.0
    _compat.replace_entry(nxt, "reward", shifted)
    assert td.get(("next", "reward")) is shifted, "TensorDict._set_str no longer writes"
    with pytest.raises(RuntimeError):  # another batch size: refused, as set refuses it
        _compat.replace_entry(nxt, "reward", torch.zeros(4, 1))
    td.lock_()
    with pytest.raises(RuntimeError):  # a locked tensordict refuses it, as set does
        _compat.replace_entry(nxt, "reward", shifted.clone())
    with pytest.raises(RuntimeError):  # also without the shape check
        _compat.replace_entry(nxt, "reward", shifted.clone(), shaped_like_entries=True)
    assert td.get(("next", "reward")) is shifted
    td.unlock_()
    again = shifted + 1.0
    _compat.replace_entry(nxt, "reward", again, shaped_like_entries=True)
    assert td.get(("next", "reward")) is again, (
        "TensorDict._set_str(validated=True) no longer writes"
    )


def test_entries_are_the_dict_a_tensordict_keeps_its_entries_in():
    td = _frames(3)
    items = _compat.entries(td)
    assert isinstance(items, dict), "TensorDict._tensordict is no longer a dict of entries"
    assert sorted(items) == sorted(td.keys()), "TensorDict._tensordict holds other keys"
    assert all(items[k] is td.get(k) for k in items)
    assert items.get("missing") is None
    td.set("added", torch.zeros(3))
    assert _compat.entries(td)["added"] is td.get("added"), "a write no longer lands there"


def test_compose_members_are_the_compose_transforms():
    from torchrl.envs import Compose, StepCounter

    compose = Compose(StepCounter(), StepCounter())
    members = _compat.compose_members(compose)
    assert list(members) == list(compose.transforms), "Compose keeps its transforms elsewhere"
    compose.append(StepCounter())
    compose.insert(0, StepCounter())
    assert len(members) == 4, "a transform added later is not in the view"
    assert list(members) == list(compose.transforms)
    assert list(reversed(members)) == list(compose.transforms)[::-1]


def test_write_to_buffer_is_extend_after_the_inverse():
    from torchrl.envs import Transform

    class Marks(Transform):  # an inverse that changes what is written
        def _inv_call(self, tensordict):
            return tensordict.set("marked", torch.ones(tensordict.shape))

    rb = ReplayBuffer(storage=LazyTensorStorage(8), transform=Marks())
    rb.extend(_frames(3))
    index = _compat.write_to_buffer(rb, _frames(2).set("marked", torch.zeros(2)))
    assert index.tolist() == [3, 4] and len(rb) == 5, (
        "ReplayBuffer._extend(data, update_priority=None) no longer writes data as extend "
        "does after its transform's inverse"
    )
    assert rb.storage[torch.arange(5)]["marked"].tolist() == [1.0, 1.0, 1.0, 0.0, 0.0]


def test_plain_sample_path_reads_what_sample_does_besides_its_core_calls():
    assert _compat.plain_sample_path(ReplayBuffer(storage=LazyTensorStorage(8))), (
        "a default ReplayBuffer no longer reads as sampling by its core calls: one of "
        "_prefetch, _pin_memory, _sample_unit, _sample_dependency, _service_shutdown, shared, "
        "_writer.tracks_generations or _collate_fn (storages.utils._collate_id) changed"
    )
    for kwargs in ({"prefetch": 2, "batch_size": 2}, {"pin_memory": True}):
        rb = ReplayBuffer(storage=LazyTensorStorage(8), **kwargs)
        assert not _compat.plain_sample_path(rb), kwargs
    rb = ReplayBuffer(storage=LazyTensorStorage(8), collate_fn=lambda x: x)
    assert not _compat.plain_sample_path(rb)


def test_count_sample_and_replay_lock_are_what_sample_uses():
    rb = ReplayBuffer(storage=LazyTensorStorage(8))
    rb.extend(_frames(4))
    rb.sample(3)
    before = rb.stats()
    _compat.count_sample(rb, 5)
    after = rb.stats()
    if "sample_calls" not in before:  # torchrl before 0.15: sample counts nothing
        assert not hasattr(rb, "_increment_counter") and after == before
    else:
        assert before["sample_calls"] == 1 and before["samples_returned"] == 3
        assert (after["sample_calls"], after["samples_returned"]) == (2, 8), (
            "ReplayBuffer.stats() no longer counts _sample_call_count_value and "
            "_sampled_item_count_value through _increment_counter"
        )
    lock = _compat.replay_lock(rb)
    with lock:  # the buffer's own lock: re-entrant, sample takes it inside
        rb.sample(2)
