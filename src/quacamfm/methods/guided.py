"""``quacamfm-guided``: QuacamFM with geometric guidance of the last flow steps (SIFT matches on
the item's crops, robust Sampson error; :mod:`quacamfm.inference.guidance`).

Spec: ``quacamfm-guided:CHECKPOINT[,last=10][,strength=1][,iters=2]...`` (any
:class:`~quacamfm.inference.guidance.GuidanceConfig` field). The checkpoint must hold a QuacamFM
(slerp) model: the guidance corrects the angular velocity on the sphere.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import torch

from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.geometry.epipolar import intrinsics_matrices
from quacamfm.inference.guidance import EpipolarGuidance, GuidanceConfig, parse_guidance_options
from quacamfm.inference.model_predictor import ModelPredictor
from quacamfm.matching.opencv_sift import sift_matches
from quacamfm.models.base import SampleOutput
from quacamfm.models.pose_flow import PoseFlowModel

from .spec import BuildContext, MethodSpec

__all__ = ["GuidedPredictor", "GUIDED"]


class GuidedPredictor(ModelPredictor):
    """A QuacamFM model sampled with :class:`~quacamfm.inference.guidance.EpipolarGuidance`.
    ``extra`` adds ``time_matching_s``, ``time_guided_flow_s`` and the guidance info."""

    def __init__(self, model: PoseFlowModel, guidance: GuidanceConfig | None = None,
                 **kw: Any) -> None:
        kw.setdefault("name", "quacamfm-guided")
        super().__init__(model, **kw)
        self.guidance = guidance or GuidanceConfig()
        self.config = dict(self.config) | {"method": "quacamfm-guided",
                                           "guidance": dataclasses.asdict(self.guidance)}

    def sample(self, feats: torch.Tensor, k: int, generator: torch.Generator, record: bool,
               item: dict[str, Any]) -> tuple[SampleOutput, dict[str, Any]]:
        for key in ("focal_px", "principal_px"):
            if key not in item:
                raise ValueError(f"{self.name}: the item has no '{key}' (intrinsics are "
                                 "needed for the epipolar error)")
        t0 = time.perf_counter()
        matches = sift_matches(self.images(item)[0].cpu(), self.guidance.sift())
        K = intrinsics_matrices(item["focal_px"], item["principal_px"])
        t1 = time.perf_counter()
        guide = EpipolarGuidance(K, matches, self.guidance, steps=self.steps)
        out = self.model.sample(feats, k, generator, steps=self.steps, solver=self.solver,
                                record=record, velocity_wrapper=guide)
        info = {"time_matching_s": t1 - t0, "time_guided_flow_s": time.perf_counter() - t1,
                **{f"guidance_{a}": b for a, b in guide.info.items()}}
        return out, info


def _build(ctx: BuildContext) -> GuidedPredictor:
    # checkpoint_of="quacamfm": the catalog has checked it holds a QuacamFM (slerp) model
    return GuidedPredictor(ctx.model, guidance=GuidanceConfig(**ctx.arg_options),
                           steps=ctx.option("steps", 30),
                           solver=ctx.option("solver", DEFAULT_SOLVER), device=ctx.device,
                           name=ctx.label, checkpoint=ctx.checkpoint)


GUIDED = MethodSpec(
    name="quacamfm-guided",
    description="QuacamFM with epipolar guidance of the last flow steps (SIFT matches, robust "
                "Sampson error; needs OpenCV)",
    build=_build,
    arg="CHECKPOINT[,last=10][,strength=1][,iters=2]: a QuacamFM checkpoint and guidance options",
    checkpoint_of="quacamfm",
    split_arg=parse_guidance_options,
    extras=(("cv2", "guidance"),),
)
