"""Uncertainty from K pose hypotheses: a per-camera spread and a chosen (medoid) hypothesis.

Poses are OpenCV ``cam_from_world`` rotations. Each hypothesis may live in its own world frame
(the flow's canonical frame, a COLMAP frame, ...), so everything here is computed on **relative
rotations** ``R_ij = R_i R_j^T`` (camera j to camera i), which do not depend on the world frame.

* Distance between hypotheses k and l: the mean, over the unordered camera pairs ``i < j``, of
  the geodesic angle between ``R^k_ij`` and ``R^l_ij`` (degrees).
* Medoid: the hypothesis with the lowest mean distance to the other hypotheses (ties: the lowest
  index). It is the "medoid of K" chosen prediction; it needs no ground truth.
* Spread of camera i: the mean, over the K - 1 other hypotheses k and over the other cameras j,
  of the geodesic angle between ``R^k_ij`` and the medoid's ``R^m_ij`` (degrees). With K = 1 or
  N = 1 the spread is 0.

:func:`hypothesis_uncertainty` is the API; :func:`medoid_prediction` re-orders a
:class:`~quacamfm.inference.predictor.Prediction` so the medoid comes first (the ``medoid:``
wrapper of :mod:`quacamfm.inference.wrappers`). Whether the spread predicts the error is
measured by :func:`quacamfm.evaluation.uncertainty.spread_error_study` (``quacamfm spread``).
"""

from __future__ import annotations

import torch

from .predictor import Prediction

__all__ = [
    "relative_rotations",
    "hypothesis_distances",
    "medoid_index",
    "hypothesis_uncertainty",
    "camera_spread",
    "per_camera_rotation_error",
    "medoid_prediction",
]


def _angle_deg(cos: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))


def relative_rotations(R: torch.Tensor) -> torch.Tensor:
    """``R (..., N, 3, 3)`` cam_from_world -> ``R_ij = R_i R_j^T``, shape ``(..., N, N, 3, 3)``."""
    return R[..., :, None, :, :] @ R[..., None, :, :, :].transpose(-1, -2)


def _rel_angle(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (degrees) between rotation stacks ``A`` and ``B`` of equal shape."""
    tr = (A * B).sum(dim=(-1, -2))  # trace(A^T B)
    return _angle_deg((tr - 1.0) / 2.0)


def _check(R: torch.Tensor, t: torch.Tensor | None) -> torch.Tensor:
    R = torch.as_tensor(R)
    if R.ndim != 4 or R.shape[-2:] != (3, 3) or R.shape[0] < 1 or R.shape[1] < 1:
        raise ValueError(f"R must have shape (K, N, 3, 3) with K, N >= 1, got {tuple(R.shape)}")
    if t is not None:
        t = torch.as_tensor(t)
        if tuple(t.shape) != (R.shape[0], R.shape[1], 3):
            raise ValueError(
                f"t must have shape ({R.shape[0]}, {R.shape[1]}, 3) like R, got {tuple(t.shape)}"
            )
    R = R.to(torch.float64)
    if not torch.isfinite(R).all():
        raise ValueError("R contains non-finite values")
    return R


def hypothesis_distances(R: torch.Tensor) -> torch.Tensor:
    """``R (K, N, 3, 3)`` -> ``(K, K)`` mean relative-rotation angle (degrees) over the pairs
    ``i < j`` between every two hypotheses (0 on the diagonal; all 0 when N = 1)."""
    R = _check(R, None)
    K, N = R.shape[:2]
    if N < 2:
        return torch.zeros(K, K, dtype=torch.float64)
    rel = relative_rotations(R)  # (K, N, N, 3, 3)
    ang = _rel_angle(rel[:, None], rel[None, :])  # (K, K, N, N)
    iu = torch.triu_indices(N, N, offset=1)
    return ang[:, :, iu[0], iu[1]].mean(-1)


def medoid_index(D: torch.Tensor) -> int:
    """Medoid of a ``(K, K)`` distance matrix: the row with the lowest sum (ties: the lowest
    index, as ``argmin`` returns the first minimum)."""
    return int(torch.argmin(D.sum(1)))


def hypothesis_uncertainty(
    R: torch.Tensor, t: torch.Tensor | None = None
) -> tuple[int, torch.Tensor]:
    """Medoid hypothesis and per-camera spread (see the module docstring).

    Args:
        R: ``(K, N, 3, 3)`` cam_from_world rotations of K hypotheses of the same N cameras.
        t: ``(K, N, 3)`` translations; only checked for shape (the distances use rotations,
            which are free of the translation scale ambiguity). May be ``None``.

    Returns:
        ``(medoid_index, spread_deg)`` with ``spread_deg`` a float64 ``(N,)`` tensor (degrees).
    """
    R = _check(R, t)
    K, N = R.shape[:2]
    if K == 1 or N == 1:
        return 0, torch.zeros(N, dtype=torch.float64)
    medoid = medoid_index(hypothesis_distances(R))
    return medoid, camera_spread(R, medoid)


def camera_spread(R: torch.Tensor, medoid: int) -> torch.Tensor:
    """``(N,)`` float64 spread of each camera around hypothesis ``medoid`` (degrees; module
    docstring) for ``R (K, N, 3, 3)``; zeros when K = 1 or N = 1."""
    R = torch.as_tensor(R, dtype=torch.float64)
    K, N = R.shape[:2]
    if K == 1 or N == 1:
        return torch.zeros(N, dtype=torch.float64)
    rel = relative_rotations(R)
    ang = _rel_angle(rel, rel[medoid][None].expand_as(rel))  # (K, N, N), diagonal 0
    others = [k for k in range(K) if k != medoid]
    return ang[others].sum(-1).mean(0) / (N - 1)  # mean over j != i, then over k != medoid


def per_camera_rotation_error(R_pred: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """``(N, 3, 3)`` predicted and true cam_from_world -> ``(N,)`` mean over j != i of the
    relative-rotation error of the pair (i, j), degrees (world-frame invariant)."""
    R_pred = torch.as_tensor(R_pred, dtype=torch.float64)
    R_gt = torch.as_tensor(R_gt, dtype=torch.float64)
    if R_pred.shape != R_gt.shape or R_pred.ndim != 3 or R_pred.shape[-2:] != (3, 3):
        raise ValueError(f"R_pred and R_gt must both be (N, 3, 3), got {tuple(R_pred.shape)} "
                         f"and {tuple(R_gt.shape)}")
    N = R_pred.shape[0]
    if N < 2:
        return torch.zeros(N, dtype=torch.float64)
    ang = _rel_angle(relative_rotations(R_pred), relative_rotations(R_gt))
    return ang.sum(-1) / (N - 1)


def medoid_prediction(pred: Prediction) -> tuple[Prediction, torch.Tensor]:
    """A :class:`~quacamfm.inference.predictor.Prediction` with the medoid moved to index 0
    (the other hypotheses keep their order) and ``extra["medoid_index"]``, ``extra["spread_deg"]``
    (list of N floats). Invalid cameras (``valid=False``) are kept as they are; the distances
    are computed on the hypotheses' rotations with non-finite entries replaced by identity."""
    R = pred.R_cam_from_world
    finite = torch.isfinite(R).flatten(2).all(-1)
    Rc = torch.where(finite[..., None, None], R, torch.eye(3, dtype=R.dtype).expand_as(R))
    medoid, spread = hypothesis_uncertainty(Rc, None)
    order = [medoid] + [k for k in range(R.shape[0]) if k != medoid]
    extra = dict(pred.extra) | {"medoid_index": medoid, "spread_deg": spread.tolist()}
    R_traj = None if pred.R_traj is None else pred.R_traj[:, order]
    t_traj = None if pred.t_traj is None else pred.t_traj[:, order]
    out = Prediction(R[order], pred.t_cam_from_world[order], pred.valid[order], extra,
                     R_traj, t_traj)
    return out, spread
