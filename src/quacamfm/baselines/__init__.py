"""Baselines and inference-time extensions evaluated in the same harness as QuacamFM.

* :mod:`.posereg` -- ``"posereg"``: one-pass pose regression on the shared trunk;
* :mod:`.diffusion` -- ``"diffusion"``: PoseDiffusion-style DDPM (no guidance) on the shared trunk;
* :mod:`.colmap` -- ``"colmap"``: incremental SfM through pycolmap (optional extra);
* :mod:`.guidance` -- ``"quacamfm-guided"``: QuacamFM with epipolar (Sampson) guidance;
* :mod:`.uncertainty` -- ``"medoid"``: medoid of K hypotheses and per-camera spread;
* :mod:`.consensus` -- ``"consensus"``: mean of K hypotheses aligned onto their medoid;
* :class:`QuacamfmLerpModel` -- ``"quacamfm-lerp"``: QuacamFM with ``rotation_path="lerp"``.

Model classes are registered in :data:`quacamfm.models.methods.METHODS`, predictors in
:data:`quacamfm.evaluation.predictors.PREDICTORS` through :data:`BASELINE_PREDICTORS`, whose
factories import their module only when called (no import cycles, optional dependencies stay
optional).
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from typing import Any

from quacamfm.models.pose_flow import PoseFlowModel

__all__ = [
    "QuacamfmLerpModel",
    "baseline_methods",
    "BASELINE_PREDICTORS",
    "register_baseline_predictors",
]


class QuacamfmLerpModel(PoseFlowModel):
    """QuacamFM-lerp under its own method name: :class:`PoseFlowModel` with
    ``rotation_path`` forced to ``"lerp"`` (so ``--method quacamfm-lerp`` needs no other
    override)."""

    def __init__(self, cfg, build_backbone: bool = True, feat_dim: int | None = None) -> None:
        if cfg.rotation_path != "lerp":
            cfg = dataclasses.replace(cfg, rotation_path="lerp")
        super().__init__(cfg, build_backbone=build_backbone, feat_dim=feat_dim)


def baseline_methods() -> dict[str, type]:
    """Model classes of the baselines: ``{"quacamfm-lerp", "posereg", "diffusion"}``."""
    from .diffusion import DiffusionModel
    from .posereg import PoseRegModel

    return {"quacamfm-lerp": QuacamfmLerpModel, "posereg": PoseRegModel,
            "diffusion": DiffusionModel}


def _lazy(module: str, attr: str) -> Callable[..., Any]:
    def factory(arg: str | None, **options: Any) -> Any:
        mod = importlib.import_module(f"quacamfm.baselines.{module}")
        cls = getattr(mod, attr)
        if cls is None:
            raise RuntimeError(f"quacamfm.baselines.{module}.{attr} is unavailable")
        return cls.from_spec(arg, **options)

    factory.__name__ = f"{attr}.from_spec"
    return factory


def _quacamfm_lerp(arg: str | None, **options: Any) -> Any:
    from quacamfm.evaluation.predictors import QuacamfmPredictor

    if not arg:
        raise ValueError("method 'quacamfm-lerp' needs a checkpoint: use quacamfm-lerp:RUN_DIR")
    pred = QuacamfmPredictor.from_spec(arg, **options)
    if getattr(pred.model.cfg, "rotation_path", None) != "lerp":
        raise ValueError(f"checkpoint {arg} is not a QuacamFM-lerp model (rotation_path="
                         f"{pred.model.cfg.rotation_path!r}); use quacamfm:{arg}")
    return pred


#: method name -> predictor factory ``(arg, **options) -> Predictor``
BASELINE_PREDICTORS: dict[str, Callable[..., Any]] = {
    "quacamfm-lerp": _quacamfm_lerp,
    "posereg": _lazy("posereg", "PoseRegPredictor"),
    "diffusion": _lazy("diffusion", "DiffusionPredictor"),
    "colmap": _lazy("colmap", "ColmapPredictor"),
    "quacamfm-guided": _lazy("guidance", "GuidedQuacamfmPredictor"),
    "medoid": _lazy("uncertainty", "MedoidPredictor"),
    "consensus": _lazy("consensus", "ConsensusPredictor"),
}


def register_baseline_predictors(registry: dict[str, Callable[..., Any]]) -> None:
    """Add :data:`BASELINE_PREDICTORS` to ``registry`` (names already there are kept)."""
    for name, factory in BASELINE_PREDICTORS.items():
        registry.setdefault(name, factory)
