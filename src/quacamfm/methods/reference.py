"""Reference methods that bound every table: ``oracle`` (the ground truth through the whole
pipeline: scores 100), ``random`` (poses drawn from the flow prior: chance level) and ``static``
(every camera at one pose: the no-motion floor)."""

from __future__ import annotations

from typing import Any

import torch

from quacamfm.flow.priors import PosePrior
from quacamfm.geometry.quaternion import rotmat_to_quat
from quacamfm.inference.predictor import Prediction, Predictor, Timer, num_frames, state_to_poses
from quacamfm.models.base import check_num_hypotheses

from .spec import MethodSpec

__all__ = ["OraclePredictor", "RandomPredictor", "StaticPredictor", "ORACLE", "RANDOM", "STATIC"]


class _ReferencePredictor(Predictor):
    """What the reference methods share: no backbone, no flow; :meth:`poses` gives the K
    hypotheses of every camera, all valid, and ``predict`` times it."""

    def poses(self, item: dict[str, Any], k: int,
              generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """``(R (K, N, 3, 3), t (K, N, 3))`` ``cam_from_world`` of the item's cameras."""
        raise NotImplementedError

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator,
        record: bool = False,
    ) -> Prediction:
        k = check_num_hypotheses(num_hypotheses)
        self.check_record(record)
        timer = Timer(self.device)
        with timer.section("total"):
            R, t = self.poses(item, k, generator)
        extra = {"time_backbone_s": 0.0, "time_flow_s": 0.0, "time_total_s": timer.parts["total"]}
        return Prediction(R, t, torch.ones(R.shape[:2], dtype=torch.bool), extra)


class OraclePredictor(_ReferencePredictor):
    """Ground truth passed through the model's output conversions (sanity check: 100 on every
    metric). The canonical targets are converted to XYZW quaternions (with a random sign per
    camera drawn from the generator, to exercise the double cover) and back via
    :func:`state_to_poses`, in float32, K times."""

    name = "oracle"

    def poses(self, item: dict[str, Any], k: int,
              generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        if "R_cam_from_world" not in item or "t_cam_from_world" not in item:
            raise ValueError("method 'oracle' needs the ground truth of every camera (e.g. "
                             "gt_cameras.npz or transforms.json covering every photo)")
        R = torch.as_tensor(item["R_cam_from_world"], dtype=torch.float32)
        t = torch.as_tensor(item["t_cam_from_world"], dtype=torch.float32)
        q = rotmat_to_quat(R)  # (N, 4) XYZW
        n = q.shape[0]
        sign = torch.randint(0, 2, (k, n, 1), generator=generator).float() * 2 - 1
        return state_to_poses(q[None] * sign, t[None].expand(k, n, 3).clone())


class RandomPredictor(_ReferencePredictor):
    """Poses drawn from the flow prior (``q0 = Exp(theta0)``, ``theta0 ~ N(0, rot_std^2 I)``,
    ``tau0 ~ N(0, trans_std^2 I)``) with the caller's generator: chance level."""

    name = "random"

    def __init__(self, device: str | torch.device = "cpu", rot_std: float = 1.0,
                 trans_std: float = 1.0) -> None:
        super().__init__(device)
        self.prior = PosePrior(rot_std=rot_std, trans_std=trans_std)
        self.config = {"method": "random", "rot_std": rot_std, "trans_std": trans_std}

    def poses(self, item: dict[str, Any], k: int,
              generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        q, tau = self.prior.sample((k, num_frames(item)), generator=generator)
        return state_to_poses(q, tau)


class StaticPredictor(_ReferencePredictor):
    """Every camera at one pose: identity ``cam_from_world`` rotation and zero translation,
    K identical hypotheses, no input read but the frame count.

    The floor of "no motion": every predicted relative rotation is the identity, so its RRA@k
    is the share of true camera pairs less than k degrees apart (high on captures that barely
    turn, zero on wide orbits). Its relative translations have zero length, which the
    PoseDiffusion protocol scores as the worst case (RTA and AUC 0); under the RelPose++
    protocol the alignment maps all its centres to the true centroid, so its camera-centre
    accuracy is the share of cameras within the threshold of that centroid (0 on orbits, not
    on captures that move little)."""

    name = "static"

    def __init__(self, device: str | torch.device = "cpu") -> None:
        super().__init__(device)
        self.config = {"method": "static"}

    def poses(self, item: dict[str, Any], k: int,
              generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        n = num_frames(item)
        return torch.eye(3).expand(k, n, 3, 3).clone(), torch.zeros(k, n, 3)


ORACLE = MethodSpec(
    name="oracle",
    description="the ground truth through the pipeline's conversions (scores 100: checks "
                "the harness)",
    build=lambda ctx: OraclePredictor(ctx.device),
    deterministic=True,
)

RANDOM = MethodSpec(
    name="random",
    description="poses drawn from the flow prior (chance level)",
    build=lambda ctx: RandomPredictor(ctx.device),
)

STATIC = MethodSpec(
    name="static",
    description="every camera at one pose (the no-motion floor: RRA@k is the share of true "
                "pairs within k degrees; RTA and AUC 0)",
    build=lambda ctx: StaticPredictor(ctx.device),
    deterministic=True,
)
