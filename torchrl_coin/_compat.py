"""The one place where TorchRL names that may move between versions are imported."""

from __future__ import annotations

from torchrl.trainers import TrainerHookBase

__all__ = ["TrainerHookBase"]
