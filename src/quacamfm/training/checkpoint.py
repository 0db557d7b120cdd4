"""Training checkpoints: atomic writes, RNG state capture, the inference-only export.

A checkpoint (``<run>/checkpoint.pt``, the dict described in :mod:`quacamfm.models.checkpoint`)
is written with :func:`torch.save` to a temporary file in the same directory, then
``os.replace``. The resolved config is also written beside it as ``config.json`` (the run
directory's config). An exported inference checkpoint (:func:`export_inference_checkpoint`) is one
self-contained file with no ``config.json`` beside it. Loading a run *directory* reads
``<dir>/config.json``; a *file*, always the config inside the file (a ``config.json`` lying
beside a file never overrides it, so two exports in one folder each load with their own
config). Reading and validation are :mod:`quacamfm.models.checkpoint`; rebuilding the model is
:func:`quacamfm.methods.load_checkpoint` (re-exported here).
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.configs.train import TrainConfig, save_config
from quacamfm.methods import load_checkpoint
from quacamfm.models.checkpoint import (
    CHECKPOINT_NAME,
    CONFIG_NAME,
    FORMAT,
    REQUIRED_KEYS,
    VERSION,
    check_model_config,
    read_checkpoint,
    resolve_checkpoint_path,
    weights_to_load,
)
from quacamfm.outputs import check_output_file
from quacamfm.utils import atomic_path

__all__ = [
    "CHECKPOINT_NAME",
    "CONFIG_NAME",
    "capture_rng",
    "restore_rng",
    "save_checkpoint",
    "read_checkpoint",
    "check_model_config",
    "load_checkpoint",
    "resolve_checkpoint_path",
    "export_inference_checkpoint",
]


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
    missing = [k for k in REQUIRED_KEYS if k not in full]
    if missing:
        raise ValueError(f"checkpoint state for {path} lacks {missing}")
    if write_config:
        save_config(cfg, path.parent / CONFIG_NAME)
    with atomic_path(path) as tmp:
        torch.save(full, tmp)
    return path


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
    sd, _ = weights_to_load(ckpt)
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
