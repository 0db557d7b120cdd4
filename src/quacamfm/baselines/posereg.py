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

from typing import Any

import roma
import torch
import torch.nn.functional as F
from torch import nn

from quacamfm.geometry.quaternion import quat_canonical_sign, quat_to_rotmat, rotmat_to_quat
from quacamfm.models.config import ModelConfig
from quacamfm.models.pose_flow import (
    PoseFlowModel,
    SampleOutput,
    geometry_precision,
    recanonicalize,
)
from quacamfm.models.velocity import FrameTokenTransformer, full_precision_dtype

__all__ = ["TrunkPoseModel", "PoseRegModel", "rot6d_to_rotmat", "PoseRegPredictor"]


def rot6d_to_rotmat(x: torch.Tensor) -> torch.Tensor:
    """``(..., 6)`` (two 3-d columns) -> ``(..., 3, 3)`` rotation by Gram-Schmidt."""
    if x.shape[-1] != 6:
        raise ValueError(f"6-d rotation must have shape (..., 6), got {tuple(x.shape)}")
    M = torch.stack([x[..., :3], x[..., 3:]], dim=-1)  # (..., 3, 2)
    return roma.special_gramschmidt(M)


class TrunkPoseModel(nn.Module):
    """Shared plumbing of the baselines: backbone build (as in
    :class:`~quacamfm.models.pose_flow.PoseFlowModel`), ``encode`` and feature lookup."""

    def __init__(self, cfg: ModelConfig, build_backbone: bool = True,
                 feat_dim: int | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self._init_backbone(build_backbone, feat_dim)

    _init_backbone = PoseFlowModel._init_backbone
    _make_backbone = PoseFlowModel._make_backbone
    encode = PoseFlowModel.encode
    _features = PoseFlowModel._features

    @staticmethod
    def _targets(batch: dict, feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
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

    def _check_feats(self, feats: torch.Tensor, num_hypotheses: int) -> int:
        if int(num_hypotheses) != num_hypotheses or num_hypotheses < 1:
            raise ValueError(f"num_hypotheses must be a positive integer, got {num_hypotheses}")
        if feats.ndim != 3 or feats.shape[-1] != self.feat_dim:
            raise ValueError(
                f"feats must have shape (B, N, {self.feat_dim}), got {tuple(feats.shape)}"
            )
        return int(num_hypotheses)

    def predict(self, images: torch.Tensor, num_hypotheses: int, generator: torch.Generator,
                steps: int | None = None, solver: str = "euler",
                record: bool = False) -> SampleOutput:
        """``sample(encode(images), ...)`` for ``images (B, N, 3, S, S)`` in [0, 1]."""
        with torch.no_grad():
            feats = self.encode(images)
        return self.sample(feats, num_hypotheses, generator, steps, solver, record)


def _output(q: torch.Tensor, tau: torch.Tensor, q_traj=None, tau_traj=None) -> SampleOutput:
    return SampleOutput(q=q, tau=tau, R_cam_from_world=quat_to_rotmat(q), t_cam_from_world=tau,
                        q_traj=q_traj, tau_traj=tau_traj)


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
        feats = self._features(batch)
        R1, t1 = self._targets(batch, feats)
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
               steps: int | None = None, solver: str = "euler",
               record: bool = False) -> SampleOutput:
        """K identical copies of the regressed poses, ``(B, K, N, .)``, frame 0 = identity."""
        if not isinstance(generator, torch.Generator):
            raise TypeError("sample needs a torch.Generator (seeded by the caller)")
        K = self._check_feats(feats, num_hypotheses)
        B, N = feats.shape[:2]
        R, t = self.regress(feats)
        q, tau = recanonicalize(rotmat_to_quat(R, check=False), t)
        q = quat_canonical_sign(q)
        q = q[:, None].expand(B, K, N, 4).contiguous()
        tau = tau[:, None].expand(B, K, N, 3).contiguous()
        if record:
            return _output(q, tau, q[None].clone(), tau[None].clone())
        return _output(q, tau)


# ------------------------------------------------------------------ predictor
def _make_predictor_class(model_cls: type, method: str, steps_attr: str | None):
    from quacamfm.evaluation.predictors import QuacamfmPredictor, Timer, _check_k

    class _BaselinePredictor(QuacamfmPredictor):
        """Checkpoint of a trunk baseline through the QuacamFM predictor's plumbing."""

        def __init__(self, model: nn.Module, steps: int = 30, **kw: Any) -> None:
            if not isinstance(model, model_cls):
                raise ValueError(f"method '{method}' needs a {model_cls.__name__} checkpoint, "
                                 f"got a {type(model).__name__} (cfg.method="
                                 f"{getattr(getattr(model, 'cfg', None), 'method', None)!r})")
            kw.setdefault("name", method)
            fixed = getattr(model, steps_attr) if steps_attr else 1
            super().__init__(model, steps=fixed, **kw)
            self.config = dict(self.config) | {"method": method, "steps": fixed}

        @classmethod
        def from_spec(cls, arg: str | None, device: str = "cpu", **_: Any):
            if not arg:
                raise ValueError(f"method '{method}' needs a checkpoint: use {method}:RUN_DIR")
            base = QuacamfmPredictor.from_spec(arg, device=device)
            return cls(base.model, device=device, checkpoint=str(arg))

        @torch.no_grad()
        def floor_parts(self, item, num_hypotheses, generator):
            """One backbone pass and one trunk pass on ``(K, N)`` inputs."""
            k = _check_k(num_hypotheses)
            images = self._images(item)
            timer = Timer(self.device)
            with timer.section("backbone"):  # and the per-sample trunk input, done once
                inputs = self.model.trunk_inputs(self.model.encode(images))
            fk = inputs.expand(k, *inputs.shape[1:]).contiguous()
            self.model.trunk_pass(fk, generator)  # warm
            with timer.section("velocity"):
                self.model.trunk_pass(fk, generator)
            return {"backbone_s": timer.parts["backbone"], "velocity_s": timer.parts["velocity"],
                    "steps": self.steps}

    _BaselinePredictor.__name__ = _BaselinePredictor.__qualname__ = (
        f"{model_cls.__name__.replace('Model', '')}Predictor")
    return _BaselinePredictor


try:
    PoseRegPredictor = _make_predictor_class(PoseRegModel, "posereg", None)
except ImportError:  # pragma: no cover - evaluation package unavailable
    PoseRegPredictor = None
