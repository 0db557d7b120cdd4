"""Typed training configuration: :class:`DataConfig`, :class:`OptimConfig`, :class:`TrainConfig`.

Every field carries a one-line help string in ``dataclasses.field(metadata={"help": ...})``
(``config_help(TrainConfig)`` lists them under dotted names, used for ``--help`` text).
``TrainConfig.to_dict()`` gives a JSON-friendly nested dict and ``TrainConfig.from_dict`` is
strict: an unknown key at any level raises ``ValueError`` naming its dotted path.
``save_config`` / ``load_config`` write / read ``config.json`` (atomically); dotted overrides
(``optim.lr=1e-3``) are applied with :func:`apply_overrides`.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quacamfm.utils import atomic_write_json, read_json

from .model import ModelConfig

__all__ = [
    "DataConfig",
    "OptimConfig",
    "TrainConfig",
    "AMP_MODES",
    "DATA_KINDS",
    "apply_overrides",
    "config_help",
    "load_config",
    "save_config",
]

AMP_MODES = ("auto", "none", "bf16", "fp16")
DATA_KINDS = ("co3d", "synthetic")


def _f(default: Any, help: str) -> Any:  # noqa: A002 - mirrors argparse's name
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata={"help": help})
    return field(default=default, metadata={"help": help})


@dataclass
class DataConfig:
    """Which dataset to read and how batches are formed."""

    kind: str = _f("co3d", "dataset kind: 'co3d' or 'synthetic' (read by the CO3D loader)")
    root: str = _f("", "dataset root directory (CO3D layout)")
    categories: list | None = _f(None, "category names; None = all seen categories present")
    subset: str = _f("fewview_dev", "CO3D set-list name (set_lists_<subset>.json)")
    n_range: tuple = _f((3, 30), "(min, max) frames per sample, drawn per batch")
    images_per_batch: int = _f(64, "upper bound on B * N images per batch and process")
    num_workers: int = _f(0, "DataLoader worker processes")
    crop: str = _f("center", "crop: 'center' or 'bbox' (square around the object mask)")
    augment: bool = _f(False, "crop and colour jitter (ignored with cached features)")
    mirror: float = _f(0.0, "probability that a training item is the left-right mirror image of "
                            "its scene (world mirrored in x; a feature cache then also holds "
                            "every mirrored frame)")
    min_frames: int = _f(50, "drop sequences with fewer frames in the split")
    max_sequences: int | None = _f(
        None, "keep at most this many training sequences per category (None: all)")

    def __post_init__(self) -> None:
        if self.kind not in DATA_KINDS:
            raise ValueError(f"DataConfig.kind must be one of {DATA_KINDS}, got {self.kind!r}")
        if isinstance(self.n_range, int):
            self.n_range = (self.n_range, self.n_range)
        self.n_range = tuple(int(v) for v in self.n_range)
        if len(self.n_range) != 2 or not 1 <= self.n_range[0] <= self.n_range[1]:
            raise ValueError(f"DataConfig.n_range must be (min, max), 1 <= min <= max: "
                             f"{self.n_range}")
        self.mirror = float(self.mirror)
        if not 0.0 <= self.mirror <= 1.0:
            raise ValueError(f"DataConfig.mirror must be a probability in [0, 1], got "
                             f"{self.mirror}")
        if self.categories is not None:
            if isinstance(self.categories, str):
                self.categories = [c for c in self.categories.split(",") if c]
            self.categories = [str(c) for c in self.categories]
        if self.max_sequences is not None and (
                isinstance(self.max_sequences, bool) or not isinstance(self.max_sequences, int)
                or self.max_sequences < 1):
            raise ValueError(f"DataConfig.max_sequences must be None or an integer >= 1, got "
                             f"{self.max_sequences!r}")
        for name in ("images_per_batch", "min_frames"):
            _check_int(self, name, 1)
        if self.images_per_batch < self.n_range[1]:
            raise ValueError(f"DataConfig.images_per_batch ({self.images_per_batch}) must be >= "
                             f"the largest frame count n_range[1] ({self.n_range[1]}): a batch "
                             "holds at least one sample of N frames")
        _check_int(self, "num_workers", 0)
        if self.crop not in ("center", "bbox"):
            raise ValueError(f"DataConfig.crop must be 'center' or 'bbox', got {self.crop!r}")


@dataclass
class OptimConfig:
    """AdamW, linear warm-up then cosine decay, clipping, EMA and mixed precision."""

    lr: float = _f(1e-4, "peak learning rate of AdamW")
    weight_decay: float = _f(0.05, "AdamW weight decay")
    betas: tuple = _f((0.9, 0.999), "AdamW betas")
    warmup_steps: int = _f(500, "linear warm-up steps from 0 to lr")
    total_steps: int = _f(100_000, "total optimiser steps (cosine decay ends here)")
    min_lr_ratio: float = _f(0.0, "final learning rate as a fraction of lr")
    grad_clip: float | None = _f(1.0, "clip the global gradient norm to this (None = off)")
    ema_decay: float | None = _f(None, "EMA decay of the weights (None = no EMA)")
    backbone_lr_scale: float = _f(
        0.1, "learning rate of the trainable backbone parameters as a fraction of lr (same "
        "warm-up and decay): pretrained ImageNet weights fine-tuned next to a randomly "
        "initialised head, where a tenth of the head's rate is a common choice (DETR: 1e-5 "
        "against 1e-4), so the early, large gradients of the "
        "untrained head do not wash out the pretrained features")
    amp: str = _f("none", "mixed precision of the network: 'auto' (bf16 where the device has "
                  "native bf16: CUDA that supports it, a CPU with AVX512-BF16 or AMX; else "
                  "float32), 'none', 'bf16' (CUDA or CPU) or 'fp16' (CUDA only)")

    def __post_init__(self) -> None:
        self.betas = tuple(float(b) for b in self.betas)
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"OptimConfig.betas must be two values in [0, 1), got {self.betas}")
        if not self.lr > 0:
            raise ValueError(f"OptimConfig.lr must be > 0, got {self.lr}")
        if self.weight_decay < 0:
            raise ValueError(f"OptimConfig.weight_decay must be >= 0, got {self.weight_decay}")
        _check_int(self, "warmup_steps", 0)
        _check_int(self, "total_steps", 1)
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"OptimConfig.min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"OptimConfig.grad_clip must be > 0 or None, got {self.grad_clip}")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"OptimConfig.ema_decay must be in (0, 1) or None, got "
                             f"{self.ema_decay}")
        if not (isinstance(self.backbone_lr_scale, (int, float))
                and not isinstance(self.backbone_lr_scale, bool)
                and 0.0 < self.backbone_lr_scale < float("inf")):
            raise ValueError(f"OptimConfig.backbone_lr_scale must be a finite number > 0, got "
                             f"{self.backbone_lr_scale!r}")
        if self.amp not in AMP_MODES:
            raise ValueError(f"OptimConfig.amp must be one of {AMP_MODES}, got {self.amp!r}")


@dataclass
class TrainConfig:
    """Everything that determines a training run (saved beside every checkpoint)."""

    model: ModelConfig = field(default_factory=ModelConfig, metadata={"help": "model"})
    data: DataConfig = field(default_factory=DataConfig, metadata={"help": "data"})
    optim: OptimConfig = field(default_factory=OptimConfig, metadata={"help": "optimiser"})
    seed: int = _f(0, "seed of every random draw (model init, sampler, flow noise)")
    out_dir: str = _f("runs/quacamfm", "run directory (checkpoint.pt, config.json, metrics.csv)")
    log_every: int = _f(10, "log metrics every this many steps")
    ckpt_every: int = _f(1000, "write the checkpoint every this many steps (and at the end)")
    cache_features: bool = _f(False, "frozen backbone only: cache its features once, train "
                                     "the transformer on them")
    feature_cache_dir: str | None = _f(None, "feature cache directory (None = <out_dir>/"
                                             "feature_cache); with model.backbone_trainable_"
                                             "blocks and model.feature_standardize the source of "
                                             "the standardisation statistics (built if missing)")
    device: str = _f("auto", "'auto' (CUDA if available), 'cpu', 'cuda' or 'cuda:<i>'")
    tensorboard: bool = _f(True, "also log to TensorBoard when torch.utils.tensorboard imports")
    progress: bool = _f(True, "show a tqdm progress bar (rank 0)")
    ddp_find_unused: bool = _f(False, "DDP find_unused_parameters")

    def __post_init__(self) -> None:
        if isinstance(self.model, dict):
            self.model = ModelConfig.from_dict(self.model)
        if isinstance(self.data, dict):
            self.data = _from_dict(DataConfig, self.data, "data")
        if isinstance(self.optim, dict):
            self.optim = _from_dict(OptimConfig, self.optim, "optim")
        _check_int(self, "seed", 0)
        _check_int(self, "log_every", 1)
        _check_int(self, "ckpt_every", 1)
        k = self.model.backbone_trainable_blocks
        if self.cache_features and not self.model.backbone_frozen:
            raise ValueError("TrainConfig.cache_features needs model.backbone_frozen=True "
                             "(a fine-tuned backbone changes its features)")
        if self.cache_features and k:
            raise ValueError(f"TrainConfig.cache_features=True cannot be combined with "
                             f"model.backbone_trainable_blocks={k}: the trained blocks change "
                             "the features at every step (set cache_features=false)")
        if self.model.feature_standardize and not (self.cache_features or k):
            raise ValueError("model.feature_standardize needs cache_features=True, or a frozen "
                             "backbone with model.backbone_trainable_blocks > 0 (the statistics "
                             "are those of the cached features of the frozen backbone)")
        if self.device != "auto" and not (
            self.device == "cpu" or self.device == "cuda" or self.device.startswith("cuda:")
        ):
            raise ValueError(f"TrainConfig.device must be 'auto', 'cpu' or 'cuda[:i]', got "
                             f"{self.device!r}")

    # -- serialisation
    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly nested dict (tuples become lists)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "model":
                out[f.name] = v.to_dict()
            elif dataclasses.is_dataclass(v):
                out[f.name] = _to_dict(v)
            else:
                out[f.name] = _plain(v)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        """Strict inverse of :meth:`to_dict` (unknown keys raise ``ValueError``)."""
        if not isinstance(d, dict):
            raise ValueError(f"TrainConfig.from_dict needs a dict, got {type(d).__name__}")
        d = dict(d)
        try:
            model = ModelConfig.from_dict(dict(d.pop("model", {})))
        except ValueError as e:
            raise ValueError(f"model: {e}") from e
        data = _from_dict(DataConfig, d.pop("data", {}), "data")
        optim = _from_dict(OptimConfig, d.pop("optim", {}), "optim")
        rest = _from_dict(_Top, d, "")
        return cls(model=model, data=data, optim=optim, **_to_dict(rest))


def _check_int(obj: Any, name: str, lo: int) -> None:
    val = getattr(obj, name)
    if isinstance(val, bool) or not isinstance(val, int) or val < lo:
        raise ValueError(f"{type(obj).__name__}.{name} must be an integer >= {lo}, got {val!r}")


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, list):
        return [_plain(x) for x in v]
    return v


def _to_dict(obj: Any) -> dict[str, Any]:
    return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}


def _from_dict(cls: type, d: Any, where: str) -> Any:
    if not isinstance(d, dict):
        raise ValueError(f"config section '{where}' must be a dict, got {type(d).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - set(fields))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ValueError(f"unknown config keys: {[prefix + k for k in unknown]}")
    kwargs = {}
    for k, v in d.items():
        default = fields[k].default
        if isinstance(default, float) and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        kwargs[k] = v
    return cls(**kwargs)


# top-level scalar fields of TrainConfig (for strict parsing without the nested sections)
_Top = dataclasses.make_dataclass(
    "_Top",
    [
        (f.name, Any, field(default=f.default))
        for f in dataclasses.fields(TrainConfig)
        if f.name not in ("model", "data", "optim")
    ],
)


def save_config(cfg: TrainConfig, path: str | os.PathLike) -> None:
    """Write ``cfg`` as JSON to ``path`` atomically."""
    atomic_write_json(path, cfg.to_dict())


def load_config(path: str | os.PathLike) -> TrainConfig:
    """Read a ``config.json``; errors name the file."""
    path = Path(path)
    d = read_json(path, "config file")
    try:
        return TrainConfig.from_dict(d)
    except (ValueError, TypeError) as e:
        raise ValueError(f"invalid config {path}: {e}") from e


def _parse_value(text: str) -> Any:
    low = text.strip().lower()
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    if "," in text:
        return [_parse_value(p) for p in text.split(",") if p.strip()]
    return text


def apply_overrides(cfg: TrainConfig, overrides: list[str] | dict[str, Any]) -> TrainConfig:
    """Return a new config with dotted ``key=value`` overrides applied (validated, strict).

    Values are parsed as JSON when possible (``1e-3``, ``[3, 10]``, ``true``), ``none`` gives
    None, ``a,b`` gives a list, anything else stays a string.
    """
    d = cfg.to_dict()
    items = overrides.items() if isinstance(overrides, dict) else None
    texts: dict[str, str] = {}
    if items is None:
        pairs = []
        for ov in overrides:
            if "=" not in ov:
                raise ValueError(f"override {ov!r} must look like key=value (e.g. optim.lr=1e-3)")
            k, v = ov.split("=", 1)
            pairs.append((k.strip(), _parse_value(v)))
            texts[k.strip()] = v
        items = pairs
    for key, val in items:
        parts = key.split(".")
        node = d
        for p in parts[:-1]:
            if not isinstance(node.get(p), dict):
                raise ValueError(f"unknown config key {key!r}")
            node = node[p]
        if parts[-1] not in node:
            raise ValueError(f"unknown config key {key!r}")
        node[parts[-1]] = _typed(key, val, texts.get(key))
    try:
        return TrainConfig.from_dict(d)
    except (TypeError, ValueError) as e:
        if not texts:
            raise ValueError(f"invalid override: {e}") from e
        given = ", ".join(f"{k}={v}" for k, v in texts.items())
        raise ValueError(f"{e} (with --set {given})") from e


#: annotation name -> accepted Python types of a config value
_KINDS: dict[str, tuple[type, ...]] = {
    "int": (int,), "float": (int, float), "str": (str,), "bool": (bool,),
    "tuple": (list, tuple), "list": (list, tuple), "dict": (dict,), "None": (type(None),),
}


def _field_of(key: str) -> Any:
    cls: Any = TrainConfig
    *path, last = key.split(".")
    for p in path:
        cls = {"model": ModelConfig, "data": DataConfig, "optim": OptimConfig}.get(p)
        if cls is None:
            return None
    return next((f for f in dataclasses.fields(cls) if f.name == last), None)


def _typed(key: str, val: Any, text: str | None) -> Any:
    """``val`` checked against the annotation of config field ``key`` (``ValueError`` naming
    the key, the value and the expected type); a number given to a text field stays text."""
    f = _field_of(key)
    if f is None:
        return val
    names = [t.strip().split("[")[0] for t in str(f.type).split("|")]
    kinds = [_KINDS[n] for n in names if n in _KINDS]
    if len(kinds) != len(names) or {"tuple", "list", "dict"} & set(names):
        return val  # sequences (and unknown annotations) are checked by the section itself
    if text is not None and "str" in names and not isinstance(val, str) and val is not None:
        return text.strip()
    ok = any(isinstance(val, k) and not (isinstance(val, bool) and bool not in k)
             for k in kinds)
    if not ok:
        shown = text if text is not None else repr(val)
        raise ValueError(f"config key {key!r} must be {' or '.join(names)}, got {shown!r}")
    return val


def config_help(cls: type = TrainConfig, prefix: str = "") -> dict[str, str]:
    """Dotted field name -> one-line help string, recursing into nested sections."""
    out: dict[str, str] = {}
    for f in dataclasses.fields(cls):
        sub = {"model": ModelConfig, "data": DataConfig, "optim": OptimConfig}.get(f.name)
        if cls is TrainConfig and sub is not None:
            out.update(config_help(sub, f"{f.name}."))
        else:
            out[prefix + f.name] = f.metadata.get("help", "")
    return out
