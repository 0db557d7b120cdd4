"""Training checkpoints: atomic writes, strict loading, RNG state capture, model reloading.

A checkpoint (``<run>/checkpoint.pt``, written with :func:`torch.save` to a temporary file in
the same directory, then ``os.replace``) is a dict::

    {"format": "quacamfm-train", "version": 1, "step": int,
     "data": {"epoch": int, "batch_in_epoch": int},      # sampler position to resume at
     "config": TrainConfig.to_dict(),
     "model": state_dict, "ema": state_dict | None,       # EMA: AveragedModel state
     "optimizer": ..., "scheduler": ..., "scaler": ... | None,
     "rng": {"torch", "cuda", "numpy", "python", "flow"}}

The resolved config is also written beside it as ``config.json`` (the run directory's
config). An exported inference checkpoint (:func:`export_inference_checkpoint`) is one
self-contained file with no ``config.json`` beside it. :func:`load_checkpoint` of a run
*directory* reads ``<dir>/config.json``; of a *file*, always the config inside the file (a
``config.json`` lying beside a file never overrides it, so two exports in one folder each load
with their own config). Everything is stored as tensors / plain Python so that
``torch.load(weights_only=True)`` reads it.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from quacamfm.outputs import check_output_file
from quacamfm.utils import atomic_path

from .config import TrainConfig, load_config, save_config

__all__ = [
    "CHECKPOINT_NAME",
    "CONFIG_NAME",
    "capture_rng",
    "restore_rng",
    "save_checkpoint",
    "read_checkpoint",
    "check_model_config",
    "load_checkpoint",
    "build_model_from_config",
    "resolve_checkpoint_path",
    "export_inference_checkpoint",
]

CHECKPOINT_NAME = "checkpoint.pt"
CONFIG_NAME = "config.json"
FORMAT = "quacamfm-train"
VERSION = 1
_REQUIRED = ("format", "version", "step", "data", "config", "model", "optimizer", "rng")


def capture_rng(flow_generator: torch.Generator | None = None) -> dict[str, Any]:
    """States of the torch (CPU, CUDA), numpy, Python and flow-noise generators."""
    np_state = np.random.get_state()
    py_state = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": {
            "keys": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "python": [py_state[0], list(py_state[1]), py_state[2]],
        "flow": flow_generator.get_state() if flow_generator is not None else None,
    }


def restore_rng(state: dict[str, Any], flow_generator: torch.Generator | None = None) -> None:
    """Inverse of :func:`capture_rng`."""
    torch.set_rng_state(state["torch"])
    if state.get("cuda") and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state(
        ("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
         n["cached_gaussian"])
    )  # fmt: skip
    p = state["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))
    if flow_generator is not None and state.get("flow") is not None:
        flow_generator.set_state(state["flow"])


def save_checkpoint(path: str | os.PathLike, state: dict[str, Any], cfg: TrainConfig,
                    write_config: bool = True) -> Path:
    """Write ``state`` (see the module docstring) atomically, and (``write_config``)
    ``config.json`` beside it."""
    path = Path(path)
    full = {"format": FORMAT, "version": VERSION, "config": cfg.to_dict(), **state}
    missing = [k for k in _REQUIRED if k not in full]
    if missing:
        raise ValueError(f"checkpoint state for {path} lacks {missing}")
    if write_config:
        save_config(cfg, path.parent / CONFIG_NAME)
    with atomic_path(path) as tmp:
        torch.save(full, tmp)
    return path


def resolve_checkpoint_path(path: str | os.PathLike) -> Path:
    """A run directory (``<dir>/checkpoint.pt``) or a checkpoint file."""
    path = Path(path)
    if path.is_dir():
        path = path / CHECKPOINT_NAME
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    return path


def _config_of(given: str | os.PathLike, path: Path, ckpt: dict) -> TrainConfig:
    """A run directory's ``config.json`` (else the copy inside); a file's own config."""
    cfg_path = path.parent / CONFIG_NAME
    if Path(given).is_dir() and cfg_path.is_file():
        return load_config(cfg_path)
    try:
        return TrainConfig.from_dict(ckpt["config"])
    except (TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {path}: the config inside is invalid: {e}") from e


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
    missing = [k for k in _REQUIRED if k not in ckpt]
    if missing:
        raise ValueError(f"checkpoint {path} lacks {missing}")
    return ckpt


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


def build_model_from_config(cfg: TrainConfig, build_backbone: bool = True) -> nn.Module:
    """The model of ``cfg.model`` from the method registry (``models.methods.build_model``)."""
    from quacamfm.models.methods import build_model

    return build_model(cfg.model, build_backbone=build_backbone)


def load_checkpoint(
    path: str | os.PathLike,
    map_location: str | torch.device = "cpu",
    use_ema: bool = True,
    build_backbone: bool = True,
) -> tuple[nn.Module, TrainConfig]:
    """Rebuild the model of a run for evaluation / prediction.

    ``path`` is a run directory or a checkpoint file. The config of a run directory is its
    ``config.json`` (falling back to the copy inside the checkpoint); that of a file is the copy
    inside it (a ``config.json`` beside a file is ignored); the EMA weights
    are loaded when present (and ``use_ema``), else the raw ones. The model is returned in eval
    mode. With ``build_backbone=False`` the backbone is skipped (cached features) and its
    weights are ignored.
    """
    given = path
    path = resolve_checkpoint_path(path)
    ckpt = read_checkpoint(path, map_location)
    cfg = _config_of(given, path, ckpt)
    check_model_config(ckpt, cfg, path)
    model = build_model_from_config(cfg, build_backbone=build_backbone)
    sd = ckpt["model"]
    if use_ema and ckpt.get("ema"):
        sd = {k[len("module."):]: v for k, v in ckpt["ema"].items() if k.startswith("module.")}
    own = model.state_dict()
    if not build_backbone:
        sd = {k: v for k, v in sd.items() if k in own}
    elif cfg.model.backbone_frozen:
        # a run trained on cached features of a frozen backbone stores no backbone weights: the
        # backbone was rebuilt above from its own config (embedded file or weights path), which
        # is what made the cache; every other tensor is still loaded strictly
        missing = {k: own[k] for k in own if k.startswith("backbone.") and k not in sd}
        sd = {**missing, **sd}
    load_state_strict(model, sd, path, "EMA" if use_ema and ckpt.get("ema") else "model")
    model.to(map_location).eval()
    return model, cfg


#: state-dict entries kept in float32 by :func:`export_inference_checkpoint` with ``half=True``
_FULL_PRECISION = ("feat_mean", "feat_std")


def export_inference_checkpoint(
    src: str | os.PathLike, dst: str | os.PathLike, half: bool = True
) -> Path:
    """Write a small inference-only copy of a training checkpoint (the embedded model).

    Keeps the weights :func:`load_checkpoint` would use (EMA if present, else the raw ones),
    optionally in float16 (the feature-standardisation statistics stay float32), with the
    resolved config; drops the optimiser, scheduler and RNG
    states. The result loads with :func:`load_checkpoint` (float16 weights are cast back to the
    model's float32 parameters) but cannot be resumed. Written atomically as one self-contained
    file (the config inside it; nothing is written beside it). ``dst`` must be a file name: an
    existing file is replaced only if it is an earlier export (``ValueError`` otherwise, and
    for a folder or the source itself), checked before the source is read.
    """
    src = resolve_checkpoint_path(src)
    dst = Path(dst)
    check_output_file(dst, inputs=[src], replaceable=_is_export(dst), overwrite_flag=None,
                      example="model.pt")
    ckpt = read_checkpoint(src)
    cfg = TrainConfig.from_dict(ckpt["config"])
    sd = ckpt["model"]
    if ckpt.get("ema"):
        sd = {k[len("module."):]: v for k, v in ckpt["ema"].items() if k.startswith("module.")}
    if half:  # weights in float16; the feature statistics stay exact (they scale every input)
        sd = {k: v.half() if v.is_floating_point() and not k.endswith(_FULL_PRECISION) else v
              for k, v in sd.items()}
    state = {
        "step": ckpt["step"],
        "data": {},
        "model": sd,
        "ema": None,
        "optimizer": None,
        "scheduler": None,
        "rng": None,
        "inference_only": True,
        "exported_from": str(src),
    }
    return save_checkpoint(dst, state, cfg, write_config=False)


def _is_export(path: Path) -> bool:
    """Whether ``path`` is a file :func:`export_inference_checkpoint` wrote."""
    if not path.is_file():
        return False
    try:
        return bool(read_checkpoint(path).get("inference_only"))
    except (ValueError, OSError):
        return False
