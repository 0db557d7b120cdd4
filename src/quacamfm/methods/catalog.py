"""The method catalog: every method in one place, and the one way to build a predictor or a
model from a name.

``CATALOG`` maps a method name to its :class:`~quacamfm.methods.spec.MethodSpec`. A method
spec string is ``[LABEL=]NAME[:ARG]`` everywhere (``eval``, ``predict``, ``bench``, ``demo``):
``quacamfm:runs/cpu_slerp``, ``Lerp=quacamfm-lerp:runs/cpu_lerp``, ``consensus:quacamfm:RUN``,
``quacamfm-guided:RUN,last=10``, ``consensus:ensemble:quacamfm:RUN_A+quacamfm:RUN_B``,
``colmap``, ``oracle``. ``quacamfm methods`` lists the catalog.

Adding a method: write ``quacamfm/methods/<name>.py`` with a ``MethodSpec`` (its predictor, and
its model class if it learns) and add it to :data:`CATALOG` below.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from quacamfm.configs.model import ModelConfig
from quacamfm.configs.train import TrainConfig
from quacamfm.extras import require
from quacamfm.inference.predictor import Predictor
from quacamfm.models.base import PoseModel
from quacamfm.models.checkpoint import (
    check_model_config,
    checkpoint_config,
    load_state_strict,
    read_checkpoint,
    resolve_checkpoint_path,
    weights_to_load,
)

from .colmap import COLMAP
from .diffusion import DIFFUSION
from .guided import GUIDED
from .posereg import POSEREG
from .quacamfm import QUACAMFM, QUACAMFM_LERP
from .reference import ORACLE, RANDOM, STATIC
from .sfm import SFM
from .spec import BuildContext, MethodSpec
from .wrappers import CONSENSUS, ENSEMBLE, MEDOID, MIRRORED, REREFERENCED

__all__ = [
    "CATALOG",
    "get_method",
    "learned_methods",
    "method_of_config",
    "check_extras",
    "parse_method_spec",
    "build_predictor",
    "build_model",
    "load_checkpoint",
    "checkpoint_method",
    "spec_checkpoints",
    "describe_methods",
]

#: method name -> spec, in the order ``quacamfm methods`` lists them
CATALOG: dict[str, MethodSpec] = {s.name: s for s in (
    QUACAMFM, QUACAMFM_LERP, POSEREG, DIFFUSION, GUIDED, SFM, COLMAP, MEDOID, CONSENSUS, ENSEMBLE,
    MIRRORED, REREFERENCED, ORACLE, RANDOM, STATIC,
)}


def get_method(name: str) -> MethodSpec:
    """The spec of ``name`` (``ValueError`` listing the catalog otherwise)."""
    key = str(name).strip().lower()
    if key not in CATALOG:
        raise ValueError(f"unknown method {name!r}; the catalog has: {', '.join(CATALOG)} "
                         "(`quacamfm methods` describes them)")
    return CATALOG[key]


def learned_methods() -> list[str]:
    """Names of the methods that train (``quacamfm train --method``)."""
    return [n for n, s in CATALOG.items() if s.learns]


def method_of_config(cfg: ModelConfig) -> str:
    """The catalog name of a model config: the learned method whose fixed fields it has
    (``quacamfm`` with ``rotation_path="lerp"`` is ``quacamfm-lerp``)."""
    d = cfg.to_dict()
    for name in learned_methods():
        if all(d.get(k) == v for k, v in CATALOG[name].config.items()):
            return name
    raise ValueError(f"no method of the catalog has model.method={cfg.method!r} with "
                     f"rotation_path={cfg.rotation_path!r}; learned methods: "
                     f"{', '.join(learned_methods())}")


def check_extras(spec: MethodSpec) -> None:
    """Refuse a method whose optional dependencies are missing, naming the install command
    (before any work is done; :func:`quacamfm.extras.require`)."""
    for module, extra in spec.extras:
        require(module, extra, f"method {spec.name!r}")


def parse_method_spec(spec: str) -> tuple[str, str, str | None]:
    """``"[LABEL=]NAME[:ARG]"`` -> ``(label, name, arg)`` with ``name`` in the catalog.

    The default label is ``name``, or ``name:<last path component of arg>``.
    """
    s = str(spec).strip()
    if not s:
        raise ValueError("empty method spec (use [LABEL=]NAME[:ARG], see `quacamfm methods`)")
    label = None
    if "=" in s.split(":", 1)[0]:
        label, s = s.split("=", 1)
        label = label.strip()
        if not label:
            raise ValueError(f"empty label in method spec {spec!r}")
    name, _, arg = s.partition(":")
    ms = get_method(name)
    name = ms.name
    arg = arg.strip() or None
    if label is None:
        label = name if arg is None else _default_label(ms, arg)
    return label, name, arg


def _default_label(ms: MethodSpec, arg: str) -> str:
    """``name:<last path component of arg>``; a joining method lists its members' labels (and
    a wrapper of one lists them too), so two ensembles never share a label."""
    if ms.joins:
        return f"{ms.name}:" + "+".join(parse_method_spec(p)[0] for p in split_joined(ms.name,
                                                                                     arg))
    if ms.wraps and "+" in arg:
        inner_label, inner, _ = parse_method_spec(arg)
        if CATALOG[inner].joins or "+" in inner_label:
            return f"{ms.name}:{inner_label}"
    return f"{ms.name}:{Path(arg.split(',')[0]).name or arg}"


def split_joined(name: str, arg: str | None) -> list[str]:
    """The method specs of a joining method's argument (``A+B+...``, at least two)."""
    parts = [p.strip() for p in (arg or "").split("+")]
    if len(parts) < 2 or not all(parts):
        raise ValueError(f"method {name!r} joins two or more method specs: use "
                         f"{name}:METHOD[:ARG]+METHOD[:ARG], e.g. "
                         f"{name}:quacamfm:RUN_A+quacamfm:RUN_B (got {name}:{arg or ''})")
    return parts


def build_model(cfg: ModelConfig, build_backbone: bool = True,
                feat_dim: int | None = None) -> PoseModel:
    """The model of ``cfg`` (its method is :func:`method_of_config`)."""
    spec = CATALOG[method_of_config(cfg)]
    return spec.model(cfg, build_backbone=build_backbone, feat_dim=feat_dim)


def load_checkpoint(
    path: str | os.PathLike,
    map_location: str | torch.device = "cpu",
    use_ema: bool = True,
    build_backbone: bool = True,
) -> tuple[PoseModel, TrainConfig]:
    """Rebuild the model of a run for evaluation / prediction.

    ``path`` is a run directory or a checkpoint file. The config is a directory's
    ``config.json``, a file's own copy (:func:`~quacamfm.models.checkpoint.checkpoint_config`);
    the EMA weights are loaded when
    present (and ``use_ema``), else the raw ones, strictly. The model is returned in eval mode.
    With ``build_backbone=False`` the backbone is skipped (cached features) and its weights are
    ignored (refused for a run with trainable backbone blocks, whose features are its own).
    """
    given = path
    path = resolve_checkpoint_path(path)
    ckpt = read_checkpoint(path, map_location)
    cfg = checkpoint_config(given, path, ckpt)
    check_model_config(ckpt, cfg, path)
    if not build_backbone and cfg.model.backbone_trainable_blocks:
        raise ValueError(f"checkpoint {path} fine-tuned the top "
                         f"{cfg.model.backbone_trainable_blocks} backbone block(s): its features "
                         "need that backbone, not cached ones (build_backbone=True)")
    model = build_model(cfg.model, build_backbone=build_backbone)
    sd, what = weights_to_load(ckpt, use_ema)
    own = model.state_dict()
    if not build_backbone:
        sd = {k: v for k, v in sd.items() if k in own}
    elif cfg.model.backbone_frozen and not cfg.model.backbone_trainable_blocks:
        # a run trained on cached features of a frozen backbone stores no backbone weights: the
        # backbone was rebuilt above from its own config (embedded file or weights path), which
        # is what made the cache; every other tensor is still loaded strictly (a run with
        # trainable backbone blocks stores its whole backbone, which is loaded strictly too)
        missing = {k: own[k] for k in own if k.startswith("backbone.") and k not in sd}
        sd = {**missing, **sd}
    load_state_strict(model, sd, path, what)
    model.to(map_location).eval()
    return model, cfg


def checkpoint_method(path: str | os.PathLike) -> str:
    """The catalog name of the model a checkpoint (run directory or file) holds, read from its
    config without building the model."""
    given = path
    path = resolve_checkpoint_path(path)
    return method_of_config(checkpoint_config(given, path, read_checkpoint(path)).model)


def _load_for(spec: MethodSpec, arg: str, device: str) -> tuple[PoseModel, str, dict]:
    ckpt_arg, arg_options = spec.split_arg(arg)
    path = Path(ckpt_arg)
    if not path.exists():
        raise FileNotFoundError(f"method {spec.name!r}: checkpoint or run directory not found: "
                                f"{path}")
    model, cfg = load_checkpoint(path, map_location=device)
    held = method_of_config(cfg.model)
    if held != spec.checkpoint_of:
        raise ValueError(f"method {spec.name!r} needs a {spec.checkpoint_of!r} checkpoint, but "
                         f"{path} holds a {held!r} model (model.method={cfg.model.method!r}, "
                         f"rotation_path={cfg.model.rotation_path!r}); use {held}:{path}")
    return model, str(path), arg_options


def spec_checkpoints(spec: str, default_checkpoint: str | os.PathLike | None = None
                     ) -> list[str]:
    """The checkpoint paths a method spec would read (wrappers followed), without loading them:
    what a command checks its outputs against before any work."""
    _label, name, arg = parse_method_spec(spec)
    ms = CATALOG[name]
    if ms.wraps:
        return spec_checkpoints(arg, default_checkpoint) if arg else []
    if ms.joins:
        return [c for part in split_joined(name, arg) for c in spec_checkpoints(part,
                                                                               default_checkpoint)]
    if ms.checkpoint_of is None:
        return []
    if arg:
        return [ms.split_arg(arg)[0]]
    return [str(default_checkpoint)] if default_checkpoint is not None else []


def build_predictor(spec: str | Predictor, default_checkpoint: str | os.PathLike | None = None,
                    **options: Any) -> Predictor:
    """A predictor from a method spec ``[LABEL=]NAME[:ARG]`` (an existing :class:`Predictor`
    passes through).

    Args:
        default_checkpoint: used by a checkpoint method given without ``:CHECKPOINT`` (e.g. the
            embedded model for ``predict``); without it such a spec is refused.
        options: ``device``, ``steps``, ``solver`` and method-specific options (ignored by the
            methods that do not use them).
    """
    if isinstance(spec, Predictor):
        return spec
    label, name, arg = parse_method_spec(spec)
    ms = CATALOG[name]
    check_extras(ms)
    options = dict(options)
    device = str(options.get("device") or "cpu")
    options["device"] = device
    ctx = BuildContext(label=label, arg=arg, options=options | {"method": name})
    if ms.wraps:
        if not arg:
            raise ValueError(f"method {name!r} wraps another method: use {name}:NAME[:ARG], "
                             f"e.g. {name}:quacamfm:RUN_DIR")
        ctx.inner = build_predictor(arg, default_checkpoint=default_checkpoint, **options)
    elif ms.joins:
        ctx.members = [build_predictor(part, default_checkpoint=default_checkpoint, **options)
                       for part in split_joined(name, arg)]
    elif ms.checkpoint_of is not None:
        if not arg:
            if default_checkpoint is None:
                raise ValueError(f"method {name!r} needs a checkpoint: use {name}:RUN_DIR (or "
                                 "a checkpoint file)")
            arg = str(default_checkpoint)
        ctx.model, ctx.checkpoint, ctx.arg_options = _load_for(ms, arg, device)
    elif arg and ms.arg is None:
        raise ValueError(f"method {name!r} takes no argument, got {name}:{arg}")
    pred = ms.build(ctx)
    pred.name = label
    pred.config = dict(pred.config) | {"spec": str(spec)}
    return pred


def describe_methods() -> str:
    """One line per catalog entry (``quacamfm methods``): name, usage, description, and whether
    it trains or needs an extra."""
    usages = {n: f"{n}:{s.arg.split(': ')[0]}" if s.arg else n for n, s in CATALOG.items()}
    width = max(len(u) for u in usages.values()) + 2
    lines = []
    for name, s in CATALOG.items():
        tags = []
        if s.learns:
            tags.append("trains")
        if s.extras:
            tags.append("needs " + ", ".join(f"quacamfm[{e}]" for _, e in s.extras))
        tag = f" [{'; '.join(tags)}]" if tags else ""
        lines.append(f"{usages[name]:<{width}}{s.description}{tag}")
    return "\n".join(lines)
