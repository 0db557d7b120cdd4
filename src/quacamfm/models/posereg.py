"""PoseReg: direct one-pass pose regression on QuacamFM's backbone and trunk (a baseline).

Same image backbone and the same :class:`~quacamfm.models.velocity.FrameTokenTransformer`
(built with the same ``ModelConfig`` width/depth) as QuacamFM, but with **no pose and no time
input**: the frame tokens are the image features plus the reference flag only. Heads:

* rotation: a **6-d** output (the two first columns of a matrix, Zhou et al. 2019) mapped to a
  rotation matrix by Gram-Schmidt (``roma.special_gramschmidt``). The 6-d map is continuous and
  has no double cover, so no sign-invariant quaternion loss is needed;
* translation: 3-d ``t_cam_from_world``.

Loss: ``cfg.loss_w_omega * mean |R_hat - R| + cfg.loss_w_trans * mean |t_hat - t|`` (L1 on the
rotation matrix as in QuacamFM's endpoint loss, weighted like QuacamFM's main rotation term, and
L1 on the translation with QuacamFM's endpoint-translation weight). Poses are in the canonical
frame of the targets (frame 0 = identity, median-scaled translations).

The regressor is deterministic: :meth:`PoseRegModel.sample` returns **K identical copies** of
the one prediction (re-canonicalised so frame 0 is exactly the identity), so best-of-K equals
first. ``steps``/``solver``/``record`` are accepted for interface compatibility and ignored
(``record`` gives a one-state trajectory).
"""

from __future__ import annotations

import roma
import torch
import torch.nn.functional as F

from quacamfm.configs.model import ModelConfig
from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.geometry.quaternion import quat_canonical_sign, rotmat_to_quat

from .base import SampleOutput, geometry_precision, recanonicalize
from .trunk import TrunkPoseModel
from .velocity import FrameTokenTransformer

__all__ = ["PoseRegModel", "rot6d_to_rotmat"]


def rot6d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """``(..., 6)`` (two 3-d columns) -> ``(..., 3, 3)`` rotation by Gram-Schmidt."""
    if x.shape[-1] != 6:
        raise ValueError(f"6-d rotation must have shape (..., 6), got {tuple(x.shape)}")
    M = torch.stack([x[..., :3], x[..., 3:]], dim=-1)  # (..., 3, 2)
    return roma.special_gramschmidt(M)


class PoseRegModel(TrunkPoseModel):
    """Direct pose regression (see the module docstring). Interface of
    :class:`~quacamfm.models.pose_flow.PoseFlowModel`."""

    def __init__(self, cfg: ModelConfig, build_backbone: bool = True,
                 feat_dim: int | None = None) -> None:
        super().__init__(cfg, build_backbone, feat_dim)
        self.net = FrameTokenTransformer(self.feat_dim, 0, {"rot": 6, "trans": 3}, cfg,
                                         use_time=False)

    def regress(self, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``feats (B, N, D)`` -> ``R (B, N, 3, 3)``, ``t (B, N, 3)`` (one pass)."""
        out = self.net(feats)  # float32 outputs (FrameTokenTransformer), even under autocast
        with geometry_precision(feats.device):
            return rot6d_to_rotmat(out["rot"]), out["trans"]

    def trunk_pass(self, feats: torch.Tensor, generator: torch.Generator) -> dict:
        """One trunk evaluation (what ``bench`` times as the per-step network cost)."""
        return self.net(feats)

    def compute_loss(self, batch: dict,
                     generator: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
        """L1 pose-regression loss; ``generator`` is unused (deterministic) but required for
        the common interface. Returns ``(loss, {"rot", "trans"})``."""
        if not isinstance(generator, torch.Generator):
            raise TypeError("compute_loss needs a torch.Generator (seeded by the caller)")
        feats = self.batch_features(batch)
        R1, t1 = self.targets(batch, feats)
        R_hat, t_hat = self.regress(feats)
        with geometry_precision(feats.device):
            losses = {"rot": F.l1_loss(R_hat, R1), "trans": F.l1_loss(t_hat, t1)}
        parts = {k: float(v.detach()) for k, v in losses.items()}
        for k, v in parts.items():
            if v != v or v in (float("inf"), float("-inf")):
                raise FloatingPointError(f"loss part '{k}' is not finite ({v})")
        total = self.cfg.loss_w_omega * losses["rot"] + self.cfg.loss_w_trans * losses["trans"]
        return total, parts

    @torch.no_grad()
    def sample(self, feats: torch.Tensor, num_hypotheses: int, generator: torch.Generator,
               steps: int | None = None, solver: str = DEFAULT_SOLVER,
               record: bool = False) -> SampleOutput:
        """K identical copies of the regressed poses, ``(B, K, N, .)``, frame 0 = identity."""
        if not isinstance(generator, torch.Generator):
            raise TypeError("sample needs a torch.Generator (seeded by the caller)")
        K = self.check_feats(feats, num_hypotheses)
        B, N = feats.shape[:2]
        R, t = self.regress(feats)
        q, tau = recanonicalize(rotmat_to_quat(R, check=False), t)
        q = quat_canonical_sign(q)
        q = q[:, None].expand(B, K, N, 4).contiguous()
        tau = tau[:, None].expand(B, K, N, 3).contiguous()
        if record:
            return SampleOutput.from_state(q, tau, q[None].clone(), tau[None].clone())
        return SampleOutput.from_state(q, tau)
