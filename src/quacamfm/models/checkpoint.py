"""Reading checkpoint files: the format, strict validation, the run's config and the weights
to load (the EMA's when present).

A checkpoint (``<run>/checkpoint.pt``) is a dict::

    {"format": "quacamfm-train", "version": 1, "step": int,
     "data": {"epoch": int, "batch_in_epoch": int},      # sampler position to resume at
     "config": TrainConfig.to_dict(),
     "model": state_dict, "ema": state_dict | None,       # EMA: AveragedModel state
     "optimizer": ..., "scheduler": ..., "scaler": ... | None,
     "rng": {"torch", "cuda", "numpy", "python", "flow"}}

Everything is stored as tensors / plain Python so that ``torch.load(weights_only=True)`` reads
it. Writing (training, resume, export) is :mod:`quacamfm.training.checkpoint`; building the
model of a checkpoint needs the method catalog (:func:`quacamfm.methods.load_checkpoint`).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from torch import nn

from quacamfm.configs.train import TrainConfig, load_config

__all__ = [
    "CHECKPOINT_NAME",
    "CONFIG_NAME",
    "FORMAT",
    "VERSION",
    "REQUIRED_KEYS",
    "resolve_checkpoint_path",
    "read_checkpoint",
    "checkpoint_config",
    "check_model_config",
    "load_state_strict",
    "weights_to_load",
]

CHECKPOINT_NAME = "checkpoint.pt"
CONFIG_NAME = "config.json"
FORMAT = "quacamfm-train"
VERSION = 1
REQUIRED_KEYS = ("format", "version", "step", "data", "config", "model", "optimizer", "rng")


def resolve_checkpoint_path(path: str | os.PathLike) -> Path:
    """A run directory (``<dir>/checkpoint.pt``) or a checkpoint file."""
    path = Path(path)
    if path.is_dir():
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    return path


def read_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict:
    """Load and validate a checkpoint file; a corrupt, truncated or foreign file raises
    ``ValueError`` naming it."""
    path = resolve_checkpoint_path(path)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - any failure to unpickle means an unreadable file
        raise ValueError(f"cannot read checkpoint {path}: not a checkpoint file, or corrupt or "
                         f"truncated ({type(e).__name__})") from e
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ValueError(f"{path} is not a QuacamFM training checkpoint")
    if ckpt.get("version") != VERSION:
        raise ValueError(f"{path}: unsupported checkpoint version {ckpt.get('version')!r}")
    missing = [k for k in REQUIRED_KEYS if k not in ckpt]
    if missing:
        raise ValueError(f"checkpoint {path} lacks {missing}")
    return ckpt


def checkpoint_config(given: str | os.PathLike, path: str | os.PathLike,
                      ckpt: dict) -> TrainConfig:
    """The config of a checkpoint: for a run *directory* (``given``), its ``config.json`` (else
    the copy inside the checkpoint); for a *file*, always the copy inside it (a ``config.json``
    lying beside a file never overrides it, so two exports in one folder each load with their
    own). ``path`` is the resolved checkpoint file."""
    cfg_path = Path(path).parent / CONFIG_NAME
    if Path(given).is_dir() and cfg_path.is_file():
        return load_config(cfg_path)
    try:
        return TrainConfig.from_dict(ckpt["config"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {path}: the config inside is invalid: {e}") from e


def weights_to_load(ckpt: dict, use_ema: bool = True) -> tuple[dict, str]:
    """``(state_dict, "EMA" | "model")``: the EMA weights when present (and ``use_ema``), else
    the raw ones."""
    if use_ema and ckpt.get("ema"):
        return ({k[len("module."):]: v for k, v in ckpt["ema"].items()
                 if k.startswith("module.")}, "EMA")
    return ckpt["model"], "model"


def check_model_config(ckpt: dict, cfg: TrainConfig, path: str | os.PathLike) -> None:
    """Refuse a checkpoint written for another model configuration (``ValueError`` naming the
    file and the differing keys). A field missing from the saved config (added to
    :class:`ModelConfig` after the checkpoint was written) counts as its default, so older
    checkpoints keep loading as long as they match on every field they record."""
    saved = ckpt["config"].get("model", {})
    try:
        saved = type(cfg.model).from_dict(dict(saved)).to_dict()
    except (TypeError, ValueError):
        pass  # unknown keys or invalid values: compare the raw dicts, which names them
    want = cfg.model.to_dict()
    diff = sorted(k for k in set(saved) | set(want) if saved.get(k) != want.get(k))
    if diff:
        detail = ", ".join(f"model.{k}: checkpoint {saved.get(k)!r} vs config {want.get(k)!r}"
                           for k in diff)
        raise ValueError(f"checkpoint {path} was written for another model config ({detail})")


def load_state_strict(module: nn.Module, sd: dict, path: str | os.PathLike, what: str) -> None:
    """``load_state_dict(strict=True)`` whose errors become ``ValueError`` naming ``path``."""
    try:
        module.load_state_dict(sd, strict=True)
    except (RuntimeError, KeyError) as e:
        raise ValueError(f"checkpoint {path}: {what} weights do not fit the model: {e}") from e
