"""Training: typed configs and presets, the loop, checkpoints/resume, torchrun DDP, logging."""

from quacamfm.configs.train import (
    DataConfig,
    OptimConfig,
    TrainConfig,
    apply_overrides,
    load_config,
)

from .checkpoint import load_checkpoint, read_checkpoint
from .presets import PRESETS, get_preset
from .trainer import NonFiniteLossError, Trainer, TrainResult, train

__all__ = [
    "DataConfig",
    "NonFiniteLossError",
    "OptimConfig",
    "PRESETS",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "apply_overrides",
    "get_preset",
    "load_checkpoint",
    "load_config",
    "read_checkpoint",
    "train",
]
