"""QuacamFM (the paper: slerp path, Hamilton-product steps on the unit-quaternion sphere) and
its ablation QuacamFM-lerp (the quaternion as a plain 4-vector), both
:class:`~quacamfm.models.pose_flow.PoseFlowModel` checkpoints run by
:class:`~quacamfm.inference.model_predictor.ModelPredictor`."""

from __future__ import annotations

from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.inference.model_predictor import ModelPredictor
from quacamfm.models.pose_flow import PoseFlowModel

from .spec import BuildContext, MethodSpec

__all__ = ["QUACAMFM", "QUACAMFM_LERP", "build_flow_predictor"]


def build_flow_predictor(ctx: BuildContext) -> ModelPredictor:
    """The flow model of ``ctx.model`` with the run's ``steps`` (default 30), ``solver``
    (default Euler, the paper's) and ``prior_scale`` (default 1, the paper's prior)."""
    return ModelPredictor(ctx.model, steps=ctx.option("steps", 30),
                          solver=ctx.option("solver", DEFAULT_SOLVER), device=ctx.device,
                          prior_scale=ctx.option("prior_scale", 1.0),
                          name=ctx.label, checkpoint=ctx.checkpoint,
                          method=ctx.options.get("method"))


QUACAMFM = MethodSpec(
    name="quacamfm",
    description="QuacamFM: quaternion-constrained flow matching (slerp path, steps on the "
                "unit-quaternion sphere), the paper's method",
    build=build_flow_predictor,
    arg="CHECKPOINT: a run directory or checkpoint file",
    model=PoseFlowModel,
    config={"method": "quacamfm", "rotation_path": "slerp"},
    checkpoint_of="quacamfm",
)

QUACAMFM_LERP = MethodSpec(
    name="quacamfm-lerp",
    description="QuacamFM-lerp, the ablation: the quaternion as a plain 4-vector (straight "
                "path, normalised Euler steps)",
    build=build_flow_predictor,
    arg="CHECKPOINT: a run directory or checkpoint file",
    model=PoseFlowModel,
    config={"method": "quacamfm", "rotation_path": "lerp"},
    checkpoint_of="quacamfm-lerp",
)
