"""The shared trunk of the baselines (PoseReg, Diffusion): the same backbone and
:class:`~quacamfm.models.velocity.FrameTokenTransformer` as QuacamFM, with their own heads.
Poses are OpenCV ``cam_from_world`` in the canonical frame (frame 0 = identity)."""

from __future__ import annotations

import torch

from .base import PoseModel
from .velocity import full_precision_dtype

__all__ = ["TrunkPoseModel"]


class TrunkPoseModel(PoseModel):
    """Shared plumbing of the trunk baselines (PoseReg, Diffusion): the targets of a batch and
    the per-sample trunk input; backbone, ``encode`` and ``predict`` come from
    :class:`~quacamfm.models.base.PoseModel`."""

    @staticmethod
    def targets(batch: dict, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        for key in ("R_cam_from_world", "t_cam_from_world"):
            if key not in batch:
                raise ValueError(f"batch is missing the target '{key}'")
        B, N = feats.shape[:2]
        dt = full_precision_dtype(feats.dtype)  # targets and losses stay >= float32 under autocast
        R1 = batch["R_cam_from_world"].to(device=feats.device, dtype=dt)
        t1 = batch["t_cam_from_world"].to(device=feats.device, dtype=dt)
        if R1.shape != (B, N, 3, 3) or t1.shape != (B, N, 3):
            raise ValueError(
                f"targets must be R_cam_from_world ({B}, {N}, 3, 3) and t_cam_from_world "
                f"({B}, {N}, 3), got {tuple(R1.shape)} and {tuple(t1.shape)}"
            )
        return R1, t1

    def trunk_inputs(self, feats: torch.Tensor) -> torch.Tensor:
        """Per-sample input of ``trunk_pass``, computed once per sample (``bench`` times it with
        the backbone): the features themselves here; subclasses may precompute more."""
        return feats
