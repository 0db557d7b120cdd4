"""An untrained tiny run (the ``tiny`` preset's model, seeded), written by the training
checkpoint writer, for the tests of loading, predict, demo and the command line."""

from __future__ import annotations

from pathlib import Path

import torch

from quacamfm.methods import build_model
from quacamfm.training.checkpoint import capture_rng, save_checkpoint
from quacamfm.training.presets import get_preset


def untrained_run(run: Path, **model) -> Path:
    """``run/checkpoint.pt`` (+ config.json) of an untrained tiny model; ``model`` overrides
    ``ModelConfig`` fields (e.g. ``rotation_path="lerp"``, ``method="diffusion"``)."""
    cfg = get_preset("tiny")
    cfg.out_dir = str(run)
    for k, v in model.items():
        setattr(cfg.model, k, v)
    torch.manual_seed(0)
    m = build_model(cfg.model)
    state = {"step": 0, "data": {"epoch": 0, "batch_in_epoch": 0}, "model": m.state_dict(),
             "ema": None, "optimizer": torch.optim.AdamW(m.parameters()).state_dict(),
             "scheduler": None, "scaler": None, "rng": capture_rng()}
    Path(run).mkdir(parents=True, exist_ok=True)
    save_checkpoint(Path(run) / "checkpoint.pt", state, cfg)
    return Path(run)
