"""Writes the small intersphinx inventories the docs build reads offline.

``python docs/_inventories/make_inventories.py`` rewrites ``<project>.inv`` here. Each lists
only the objects these docs link to, under their public names and under the module paths
autodoc shows (``Bases: ...``), each pointing at its page in that project's online docs.
``conf.py`` pairs every inventory with the online base URL, so links go there.
"""

from __future__ import annotations

import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent

TORCH = {
    "torch.Tensor": ("class", "tensors.html#torch.Tensor"),
    "torch.nn.Module": ("class", "generated/torch.nn.Module.html#torch.nn.Module"),
    "torch.Generator": ("class", "generated/torch.Generator.html#torch.Generator"),
    "torch.device": ("class", "tensor_attributes.html#torch.device"),
    "torch.dtype": ("class", "tensor_attributes.html#torch.dtype"),
    "torch.optim.Adam": ("class", "generated/torch.optim.Adam.html#torch.optim.Adam"),
    "torch.optim.Optimizer": ("class", "optim.html#torch.optim.Optimizer"),
    "torch.load": ("function", "generated/torch.load.html#torch.load"),
    "torch.save": ("function", "generated/torch.save.html#torch.save"),
}

TENSORDICT = {
    "tensordict.TensorDict": ("class", "reference/generated/tensordict.TensorDict.html"),
    "tensordict._td.TensorDict": ("class", "reference/generated/tensordict.TensorDict.html"),
    "tensordict.TensorDictBase": ("class", "reference/generated/tensordict.TensorDictBase.html"),
    "tensordict.base.TensorDictBase": (
        "class",
        "reference/generated/tensordict.TensorDictBase.html",
    ),
    "tensordict.nn.TensorDictModule": (
        "class",
        "reference/generated/tensordict.nn.TensorDictModule.html",
    ),
    "tensordict.nn.TensorDictModuleBase": (
        "class",
        "reference/generated/tensordict.nn.TensorDictModuleBase.html",
    ),
    "tensordict.nn.TensorDictSequential": (
        "class",
        "reference/generated/tensordict.nn.TensorDictSequential.html",
    ),
}

# public name -> (role, page stem, other module paths of the same object)
_TORCHRL = {
    "torchrl.envs.Transform": (
        "class",
        "torchrl.envs.transforms.Transform",
        [
            "torchrl.envs.transforms.Transform",
            "torchrl.envs.transforms._base.Transform",
            "torchrl.envs.transforms.transforms.Transform",
        ],
    ),
    "torchrl.envs.TransformedEnv": (
        "class",
        "torchrl.envs.transforms.TransformedEnv",
        ["torchrl.envs.transforms.TransformedEnv", "torchrl.envs.transforms._base.TransformedEnv"],
    ),
    "torchrl.envs.Compose": (
        "class",
        "torchrl.envs.transforms.Compose",
        ["torchrl.envs.transforms.Compose", "torchrl.envs.transforms._base.Compose"],
    ),
    "torchrl.envs.RewardSum": (
        "class",
        "torchrl.envs.transforms.RewardSum",
        ["torchrl.envs.transforms.RewardSum", "torchrl.envs.transforms._reward.RewardSum"],
    ),
    "torchrl.envs.StepCounter": (
        "class",
        "torchrl.envs.transforms.StepCounter",
        ["torchrl.envs.transforms.StepCounter", "torchrl.envs.transforms._env.StepCounter"],
    ),
    "torchrl.envs.RewardScaling": (
        "class",
        "torchrl.envs.transforms.RewardScaling",
        [
            "torchrl.envs.transforms.RewardScaling",
            "torchrl.envs.transforms._normalization.RewardScaling",
        ],
    ),
    "torchrl.envs.MultiStepTransform": (
        "class",
        "torchrl.envs.transforms.MultiStepTransform",
        [
            "torchrl.envs.transforms.MultiStepTransform",
            "torchrl.envs.transforms.rb_transforms.MultiStepTransform",
        ],
    ),
    "torchrl.envs.GymEnv": ("class", "torchrl.envs.GymEnv", ["torchrl.envs.libs.gym.GymEnv"]),
    "torchrl.envs.EnvBase": ("class", "torchrl.envs.EnvBase", ["torchrl.envs.common.EnvBase"]),
    "torchrl.envs.check_env_specs": (
        "function",
        "torchrl.envs.utils.check_env_specs",
        ["torchrl.envs.utils.check_env_specs"],
    ),
    "torchrl.data.ReplayBuffer": (
        "class",
        "torchrl.data.ReplayBuffer",
        [
            "torchrl.data.replay_buffers.ReplayBuffer",
            "torchrl.data.replay_buffers.replay_buffers.ReplayBuffer",
        ],
    ),
    "torchrl.data.LazyTensorStorage": (
        "class",
        "torchrl.data.replay_buffers.LazyTensorStorage",
        [
            "torchrl.data.replay_buffers.LazyTensorStorage",
            "torchrl.data.replay_buffers.storages.LazyTensorStorage",
        ],
    ),
    "torchrl.data.PrioritizedSampler": (
        "class",
        "torchrl.data.replay_buffers.PrioritizedSampler",
        [
            "torchrl.data.replay_buffers.PrioritizedSampler",
            "torchrl.data.replay_buffers.samplers.PrioritizedSampler",
        ],
    ),
    "torchrl.data.Sampler": (
        "class",
        "torchrl.data.replay_buffers.Sampler",
        ["torchrl.data.replay_buffers.Sampler", "torchrl.data.replay_buffers.samplers.Sampler"],
    ),
    "torchrl.data.Composite": (
        "class",
        "torchrl.data.Composite",
        ["torchrl.data.tensor_specs.Composite"],
    ),
    "torchrl.data.Bounded": (
        "class",
        "torchrl.data.Bounded",
        ["torchrl.data.tensor_specs.Bounded"],
    ),
    "torchrl.data.Unbounded": (
        "class",
        "torchrl.data.Unbounded",
        ["torchrl.data.tensor_specs.Unbounded"],
    ),
    "torchrl.objectives.DQNLoss": (
        "class",
        "torchrl.objectives.DQNLoss",
        ["torchrl.objectives.dqn.DQNLoss"],
    ),
    "torchrl.objectives.SoftUpdate": (
        "class",
        "torchrl.objectives.SoftUpdate",
        ["torchrl.objectives.utils.SoftUpdate"],
    ),
    "torchrl.objectives.HardUpdate": (
        "class",
        "torchrl.objectives.HardUpdate",
        ["torchrl.objectives.utils.HardUpdate"],
    ),
    "torchrl.objectives.LossModule": (
        "class",
        "torchrl.objectives.LossModule",
        ["torchrl.objectives.common.LossModule"],
    ),
    "torchrl.modules.QValueActor": (
        "class",
        "torchrl.modules.tensordict_module.QValueActor",
        [
            "torchrl.modules.tensordict_module.QValueActor",
            "torchrl.modules.tensordict_module.actors.QValueActor",
        ],
    ),
    "torchrl.modules.EGreedyModule": (
        "class",
        "torchrl.modules.tensordict_module.EGreedyModule",
        [
            "torchrl.modules.tensordict_module.EGreedyModule",
            "torchrl.modules.tensordict_module.exploration.EGreedyModule",
        ],
    ),
    "torchrl.modules.MLP": ("class", "torchrl.modules.MLP", ["torchrl.modules.models.models.MLP"]),
    "torchrl.trainers.Trainer": (
        "class",
        "torchrl.trainers.Trainer",
        ["torchrl.trainers.trainers.Trainer"],
    ),
    "torchrl.trainers.TrainerHookBase": (
        "class",
        "torchrl.trainers.TrainerHookBase",
        ["torchrl.trainers.trainers.TrainerHookBase"],
    ),
    "torchrl.trainers.algorithms.DQNTrainer": (
        "class",
        "torchrl.trainers.algorithms.DQNTrainer",
        ["torchrl.trainers.algorithms.dqn.DQNTrainer"],
    ),
    "torchrl.collectors.Collector": (
        "class",
        "torchrl.collectors.Collector",
        ["torchrl.collectors._single.Collector"],
    ),
    "torchrl.collectors.SyncDataCollector": ("class", "torchrl.collectors.SyncDataCollector", []),
    "torchrl.record.loggers.get_logger": (
        "function",
        "torchrl.record.loggers.get_logger",
        ["torchrl.record.get_logger"],
    ),
}
TORCHRL = {}
for _name, (_role, _page, _aliases) in _TORCHRL.items():
    for _n in [_name, *_aliases]:
        TORCHRL[_n] = (_role, f"reference/generated/{_page}.html")

GYMNASIUM = {
    "gymnasium.Env": ("class", "api/env/#gymnasium.Env"),
    "gymnasium.make": ("function", "api/registry/make/#gymnasium.make"),
    "gymnasium.Wrapper": ("class", "api/wrappers/#gymnasium.Wrapper"),
    "gymnasium.spaces.Discrete": ("class", "api/spaces/fundamental/#gymnasium.spaces.Discrete"),
}


def write(path: Path, project: str, version: str, objects: dict[str, tuple[str, str]]) -> None:
    header = (
        "# Sphinx inventory version 2\n"
        f"# Project: {project}\n"
        f"# Version: {version}\n"
        "# The remainder of this file is compressed using zlib.\n"
    ).encode()
    body = "".join(f"{name} py:{role} 1 {uri} -\n" for name, (role, uri) in sorted(objects.items()))
    path.write_bytes(header + zlib.compress(body.encode()))


def main() -> None:
    write(HERE / "torch.inv", "PyTorch", "stable", TORCH)
    write(HERE / "tensordict.inv", "tensordict", "stable", TENSORDICT)
    write(HERE / "torchrl.inv", "torchrl", "stable", TORCHRL)
    write(HERE / "gymnasium.inv", "Gymnasium", "stable", GYMNASIUM)


if __name__ == "__main__":
    main()
