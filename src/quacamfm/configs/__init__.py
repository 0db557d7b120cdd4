"""Typed configurations: :class:`ModelConfig` (the pose model) and :class:`TrainConfig`
(data, optimisation and run settings, holding a ``ModelConfig``). Pure dataclasses, no torch."""

from .model import ModelConfig
from .train import (
    AMP_MODES,
    DATA_KINDS,
    DataConfig,
    OptimConfig,
    TrainConfig,
    apply_overrides,
    config_help,
    load_config,
    save_config,
)

__all__ = [
    "AMP_MODES",
    "DATA_KINDS",
    "DataConfig",
    "ModelConfig",
    "OptimConfig",
    "TrainConfig",
    "apply_overrides",
    "config_help",
    "load_config",
    "save_config",
]
