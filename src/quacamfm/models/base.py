"""What every pose model shares: the backbone and ``encode``, the sampled output, the canonical
frame of a sample and the precision policy of the geometry around the network.

Rotations are unit quaternions in **XYZW** order; poses are ``cam_from_world`` in OpenCV axes.
A pose model (:class:`PoseModel` subclass) provides

* ``encode(images (B, N, 3, S, S), focal_ndc=None) -> feats (B, N, D)`` (the frozen or trained
  backbone; ``D = D_feat``, or ``D_feat + 2`` with the frames' log focal lengths appended when
  the model is focal-conditioned, ``cfg.focal_input``, see ``models/camera_input.py``),
* ``compute_loss(batch, generator) -> (loss, parts)``,
* ``sample(feats, num_hypotheses, generator, steps, solver, record) -> SampleOutput``,
* ``predict(images, ...)`` = ``sample(encode(images), ...)``,
* ``can_record``: whether ``sample(record=True)`` returns the states of the whole path (a
  declared capability, not probed),
* ``has_prior_scale``: whether ``sample`` takes ``prior_scale`` (the flow models, whose
  prior draws it scales; declared, not probed).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from quacamfm.configs.model import ModelConfig
from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.geometry.quaternion import quat_inv, quat_mul, quat_to_rotmat

from .backbones import build_backbone
from .camera_input import FOCAL_CHANNELS, append_focal, item_focal_ndc

__all__ = [
    "PoseModel",
    "SampleOutput",
    "check_num_hypotheses",
    "geometry_precision",
    "recanonicalize",
]


def check_num_hypotheses(num_hypotheses: int) -> int:
    """``num_hypotheses`` as an ``int`` >= 1 (``ValueError`` naming the value otherwise)."""
    if isinstance(num_hypotheses, bool) or int(num_hypotheses) != num_hypotheses \
            or num_hypotheses < 1:
        raise ValueError(f"num_hypotheses must be a positive integer, got {num_hypotheses!r}")
    return int(num_hypotheses)


@dataclass
class SampleOutput:
    """Sampled poses in the canonical frame (frame 0 = identity). Quaternions XYZW.

    Attributes:
        q: ``(B, K, N, 4)`` unit quaternions.
        tau: ``(B, K, N, 3)`` translations (= ``t_cam_from_world``).
        R_cam_from_world: ``(B, K, N, 3, 3)``.
        t_cam_from_world: ``(B, K, N, 3)``.
        q_traj: ``(T, B, K, N, 4)`` re-canonicalised states of the whole path (T = steps + 1),
            or None.
        tau_traj: ``(T, B, K, N, 3)`` or None.
    """

    q: torch.Tensor
    tau: torch.Tensor
    R_cam_from_world: torch.Tensor
    t_cam_from_world: torch.Tensor
    q_traj: torch.Tensor | None = None
    tau_traj: torch.Tensor | None = None

    @classmethod
    def from_state(cls, q: torch.Tensor, tau: torch.Tensor, q_traj: torch.Tensor | None = None,
                   tau_traj: torch.Tensor | None = None) -> SampleOutput:
        """From quaternions ``q (..., 4)`` XYZW and translations ``tau (..., 3)``."""
        return cls(q=q, tau=tau, R_cam_from_world=quat_to_rotmat(q), t_cam_from_world=tau,
                   q_traj=q_traj, tau_traj=tau_traj)


def geometry_precision(device: torch.device | str):
    """Context in which autocast is off: the geometry around the network (targets, paths,
    endpoint reconstruction, losses, re-canonicalisation) runs in float32 (or float64) while a
    surrounding ``torch.autocast`` lowers only the network's matrix products. In bf16 a product
    ``R^T R`` is off by ~1e-2, enough to fail the rotation check and to blur a 15-degree
    threshold."""
    return torch.autocast(device_type=torch.device(device).type, enabled=False)


def recanonicalize(q: torch.Tensor, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Make frame 0 the identity: ``q (..., N, 4)`` XYZW, ``tau (..., N, 3)`` cam_from_world ->
    ``q_i (x) q_0^-1`` and ``tau_i - R(q_i') tau_0`` (relative poses unchanged). Runs at the
    inputs' precision even inside an autocast region."""
    with geometry_precision(q.device):
        q_new = quat_mul(q, quat_inv(q[..., :1, :]))
        q_new = q_new / q_new.norm(dim=-1, keepdim=True)
        tau_new = tau - (quat_to_rotmat(q_new) @ tau[..., :1, :, None])[..., 0]
    return q_new, tau_new


class PoseModel(nn.Module):
    """Base of the pose models: the backbone (built from ``cfg``), :meth:`encode` and the feature
    lookup of a batch. Subclasses build their heads in ``__init__`` after calling this one and
    implement ``compute_loss`` and ``sample``.

    Args:
        cfg: the :class:`ModelConfig`.
        build_backbone: build ``self.backbone`` (needed by :meth:`encode`/:meth:`predict`).
            ``False`` when training on cached features; ``self.backbone`` is then ``None``.
        feat_dim: size of the image features. Required only to skip the backbone build
            cheaply; if ``None`` and ``build_backbone=False`` it is read from a randomly
            initialised backbone of the configured kind (no weights are loaded).
    """

    #: ``sample(record=True)`` returns the states of the whole path
    can_record: bool = True
    #: ``sample`` takes ``prior_scale`` (see :meth:`quacamfm.flow.PosePrior.sample`)
    has_prior_scale: bool = False

    def __init__(
        self, cfg: ModelConfig, build_backbone: bool = True, feat_dim: int | None = None
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone: nn.Module | None = None
        if build_backbone:
            self.backbone = self._make_backbone(cfg.backbone_weights)
            bb_dim = int(self.backbone.feat_dim)
            if feat_dim is not None and int(feat_dim) != bb_dim:
                raise ValueError(
                    f"feat_dim={feat_dim} does not match backbone '{cfg.backbone}' ({bb_dim})"
                )
            feat_dim = bb_dim
        elif feat_dim is None:
            feat_dim = int(self._make_backbone("random").feat_dim)
        self.feat_dim = int(feat_dim)
        self.focal_input = bool(getattr(cfg, "focal_input", False))
        #: channels of ``feats`` as ``sample`` takes them: D_feat, + 2 with ``cfg.focal_input``
        self.input_dim = self.feat_dim + (FOCAL_CHANNELS if self.focal_input else 0)

    def _make_backbone(self, weights: str | None) -> nn.Module:
        cfg = self.cfg
        return build_backbone(
            cfg.backbone, weights=weights, frozen=cfg.backbone_frozen,
            trainable_blocks=cfg.backbone_trainable_blocks, **cfg.backbone_kwargs()
        )

    def encode(self, images: torch.Tensor, focal_ndc: torch.Tensor | None = None) -> torch.Tensor:
        """``images (B, N, 3, S, S)`` float RGB in [0, 1] -> ``feats (B, N, D_feat)``; a
        focal-conditioned model (``cfg.focal_input``) also needs ``focal_ndc (B, N, 2)``, the
        crops' focal lengths in NDC, and returns ``(B, N, D_feat + 2)`` (:meth:`with_camera`).
        Other models ignore ``focal_ndc``."""
        return self.with_camera(self.image_features(images), focal_ndc)

    def image_features(self, images: torch.Tensor) -> torch.Tensor:
        """The backbone's features ``(B, N, D_feat)`` of ``images (B, N, 3, S, S)`` in [0, 1]."""
        if self.backbone is None:
            raise RuntimeError(
                f"{type(self).__name__} was built with build_backbone=False; pass cached "
                "'features'"
            )
        if images.ndim != 5 or images.shape[2] != 3:
            raise ValueError(f"images must have shape (B, N, 3, S, S), got {tuple(images.shape)}")
        B, N = images.shape[:2]
        feats = self.backbone(images.flatten(0, 1))
        return feats.reshape(B, N, -1)

    def with_camera(self, feats: torch.Tensor, focal_ndc: torch.Tensor | None) -> torch.Tensor:
        """Image features ``(B, N, D_feat)`` -> the model's input ``(B, N, input_dim)``: the
        features themselves, or with ``cfg.focal_input`` the features and ``log(focal_ndc)``
        (:func:`~quacamfm.models.camera_input.append_focal`; ``ValueError`` without it)."""
        return append_focal(feats, focal_ndc) if self.focal_input else feats

    def batch_features(self, batch: dict) -> torch.Tensor:
        """``batch["features"] (B, N, D_feat)``, or the backbone's features of
        ``batch["images"]``; with ``cfg.focal_input`` followed by the log focal lengths of the
        batch's ``"focal_px"`` / ``"image_hw"`` (``(B, N, D_feat + 2)``, :meth:`with_camera`)."""
        if "features" in batch and batch["features"] is not None:
            feats = batch["features"]
        elif "images" in batch:
            feats = self.image_features(batch["images"])
        else:
            raise ValueError("batch needs 'features' (B, N, D_feat) or 'images' (B, N, 3, S, S)")
        if feats.ndim != 3 or feats.shape[-1] != self.feat_dim:
            raise ValueError(
                f"batch features must have shape (B, N, {self.feat_dim}), got {tuple(feats.shape)}"
            )
        return self.with_camera(feats, item_focal_ndc(batch) if self.focal_input else None)

    def check_feats(self, feats: torch.Tensor, num_hypotheses: int) -> int:
        """Check ``feats (B, N, D_feat)`` and return ``num_hypotheses`` as an int >= 1."""
        k = check_num_hypotheses(num_hypotheses)
        if feats.ndim != 3 or feats.shape[-1] != self.input_dim:
            raise ValueError(
                f"feats must have shape (B, N, {self.input_dim}), got {tuple(feats.shape)}"
                + (" (image features + log focal: encode with focal_ndc)"
                   if self.focal_input else "")
            )
        return k

    def sample(self, feats: torch.Tensor, num_hypotheses: int, generator: torch.Generator,
               steps: int | None = None, solver: str = DEFAULT_SOLVER,
               record: bool = False) -> SampleOutput:
        raise NotImplementedError

    def predict(self, images: torch.Tensor, num_hypotheses: int, generator: torch.Generator,
                steps: int | None = 30, solver: str = DEFAULT_SOLVER,
                record: bool = False, focal_ndc: torch.Tensor | None = None) -> SampleOutput:
        """``sample(encode(images, focal_ndc), ...)`` for ``images (B, N, 3, S, S)`` in [0, 1]
        (``focal_ndc (B, N, 2)``: needed by a focal-conditioned model only)."""
        with torch.no_grad():
            feats = self.encode(images, focal_ndc)
        return self.sample(feats, num_hypotheses, generator, steps, solver, record)
