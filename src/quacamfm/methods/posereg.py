"""PoseReg: one-pass pose regression on QuacamFM's backbone and trunk (a baseline;
:class:`~quacamfm.models.posereg.PoseRegModel`)."""

from __future__ import annotations

from quacamfm.inference.model_predictor import TrunkModelPredictor
from quacamfm.models.posereg import PoseRegModel

from .spec import BuildContext, MethodSpec

__all__ = ["POSEREG", "build_trunk_predictor"]


def build_trunk_predictor(ctx: BuildContext) -> TrunkModelPredictor:
    """A trunk baseline's checkpoint (its step count is the model's)."""
    return TrunkModelPredictor(ctx.model, device=ctx.device, name=ctx.label,
                               checkpoint=ctx.checkpoint, method=ctx.options.get("method"))


POSEREG = MethodSpec(
    name="posereg",
    description="PoseReg: direct one-pass regression of the poses (6-d rotations), same "
                "backbone and trunk as QuacamFM",
    build=build_trunk_predictor,
    arg="CHECKPOINT: a run directory or checkpoint file",
    model=PoseRegModel,
    config={"method": "posereg"},
    checkpoint_of="posereg",
    deterministic=True,
)
