"""``quacamfm-guided``: QuacamFM with geometric guidance of the last flow steps (robust Sampson
error of matches; :mod:`quacamfm.inference.guidance`).

Spec: ``quacamfm-guided:CHECKPOINT[,matcher=xfeat][,last=10][,strength=1][,iters=2]...`` (any
:class:`~quacamfm.inference.guidance.GuidanceConfig` field). The matches come from the matcher
interface of ``quacamfm-sfm`` (:mod:`quacamfm.matching`; ``matcher=xfeat|sift|aliked|disk``, run
on the full-resolution photos and mapped into the crops' pixels) or from OpenCV SIFT on the
crops (``matcher=opencv-sift``); by default XFeat + LighterGlue when the ``matching`` extra is
installed, else OpenCV SIFT with one warning (:mod:`quacamfm.inference.guidance_matches`). The
checkpoint must hold a QuacamFM (slerp) model: the guidance corrects the angular velocity on the
sphere.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import torch

from quacamfm.extras import require
from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.geometry.epipolar import intrinsics_matrices
from quacamfm.inference.guidance import EpipolarGuidance, GuidanceConfig, parse_guidance_options
from quacamfm.inference.guidance_matches import OPENCV_SIFT, GuidanceMatcher
from quacamfm.inference.model_predictor import ModelPredictor
from quacamfm.models.base import SampleOutput
from quacamfm.models.pose_flow import PoseFlowModel

from .spec import BuildContext, MethodSpec

__all__ = ["GuidedPredictor", "GUIDED"]


class GuidedPredictor(ModelPredictor):
    """A QuacamFM model sampled with :class:`~quacamfm.inference.guidance.EpipolarGuidance`.
    ``extra`` adds ``time_matching_s``, ``time_guided_flow_s``, the guidance info and
    ``guidance_matcher`` / ``guidance_match_source`` (the matches used: which matcher, on the
    ``originals`` or the ``crops``). The matcher is built here (``guidance.matcher``, see
    :class:`~quacamfm.inference.guidance_matches.GuidanceMatcher`)."""

    reads_files = True  # matches on the full-resolution photos (or the crops)

    def __init__(self, model: PoseFlowModel, guidance: GuidanceConfig | None = None,
                 **kw: Any) -> None:
        kw.setdefault("name", "quacamfm-guided")
        super().__init__(model, **kw)
        self.guidance = guidance or GuidanceConfig()
        self.matcher = GuidanceMatcher(self.guidance.matcher, device=str(self.device))
        self.config = dict(self.config) | {"method": "quacamfm-guided",
                                           "guidance": dataclasses.asdict(self.guidance),
                                           "guidance_matcher": self.matcher.describe()}

    def sample(self, feats: torch.Tensor, k: int, generator: torch.Generator, record: bool,
               item: dict[str, Any]) -> tuple[SampleOutput, dict[str, Any]]:
        for key in ("focal_px", "principal_px"):
            if key not in item:
                raise ValueError(f"{self.name}: the item has no '{key}' (intrinsics are "
                                 "needed for the epipolar error)")
        t0 = time.perf_counter()
        matches, source = self.matcher(item, self.images(item)[0].cpu(), self.guidance.sift(),
                                       originals=self.guidance.originals)
        K = intrinsics_matrices(item["focal_px"], item["principal_px"])
        t1 = time.perf_counter()
        guide = EpipolarGuidance(K, matches, self.guidance, steps=self.steps)
        out = self.model.sample(feats, k, generator, steps=self.steps, solver=self.solver,
                                record=record, velocity_wrapper=guide, **self.sample_options())
        info = {"time_matching_s": t1 - t0, "time_guided_flow_s": time.perf_counter() - t1,
                **{f"guidance_{a}": b for a, b in (guide.info | source).items()}}
        return out, info


def _split_arg(arg: str) -> tuple[str, dict[str, Any]]:
    """The guidance options; ``matcher=opencv-sift`` without OpenCV is refused here, before the
    checkpoint is read (a learned matcher's packages are checked when it is built)."""
    head, opts = parse_guidance_options(arg)
    if opts.get("matcher") == OPENCV_SIFT:
        require("cv2", "guidance", "method 'quacamfm-guided' with matcher=opencv-sift")
    return head, opts


def _build(ctx: BuildContext) -> GuidedPredictor:
    # checkpoint_of="quacamfm": the catalog has checked it holds a QuacamFM (slerp) model
    return GuidedPredictor(ctx.model, guidance=GuidanceConfig(**ctx.arg_options),
                           steps=ctx.option("steps", 30),
                           solver=ctx.option("solver", DEFAULT_SOLVER), device=ctx.device,
                           prior_scale=ctx.option("prior_scale", 1.0),
                           name=ctx.label, checkpoint=ctx.checkpoint)


GUIDED = MethodSpec(
    name="quacamfm-guided",
    description="QuacamFM with epipolar guidance of the last flow steps (robust Sampson error of "
                "the matches of quacamfm-sfm's matcher interface, XFeat + LighterGlue by "
                "default; without quacamfm[matching] it falls back to OpenCV SIFT on the crops, "
                "quacamfm[guidance], with a warning)",
    build=_build,
    arg="CHECKPOINT[,matcher=xfeat][,last=10][,strength=1][,iters=2]: a QuacamFM checkpoint and "
        "guidance options (matcher: xfeat, sift, aliked, disk or opencv-sift)",
    checkpoint_of="quacamfm",
    split_arg=_split_arg,
)
