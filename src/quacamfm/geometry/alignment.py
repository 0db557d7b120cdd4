"""Similarity alignment of points and of camera poses.

* :func:`umeyama` -- least-squares similarity between corresponding points (Umeyama 1991);
* :func:`rotation_mean` -- chordal L2 mean of rotations (SVD projection of their sum);
* :func:`rotation_angle_deg` -- the geodesic angle of rotation matrices (numpy; the torch
  metric of the evaluation layer is ``evaluation.metrics.rotation_angle_deg``);
* :func:`align_poses` -- the similarity ``world_dst = s Q world_src + d`` that carries one
  set of ``cam_from_world`` poses onto another: ``Q`` from the cameras' rotations
  (``R_dst_i ~ R_src_i Q^T``), then ``s`` and ``d`` by least squares on the centres; usable
  with one camera (``s = 1``) and with collinear centres, where a point fit is not;
* :func:`apply_similarity` -- poses expressed in the aligned world.

Poses are OpenCV ``cam_from_world``: ``x_cam = R x_world + t``, centre ``C = -R^T t``.
Arrays are float64 numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["umeyama", "rotation_mean", "Similarity", "align_poses", "apply_similarity"]

_DT = torch.float64


def umeyama(
    src: torch.Tensor, dst: torch.Tensor, with_scale: bool = True
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991), ``R`` a proper rotation.

    Args:
        src, dst: ``(N, D)`` corresponding points.
        with_scale: fit ``s`` (else ``s = 1``).

    Returns:
        ``(s () , R (D, D), t (D,))`` float64 tensors. The reflection guard flips the sign of the
        smallest singular direction when ``det(U V^T) < 0`` so ``det R = +1``. If ``src`` has
        zero spread, ``s = 0`` (with scale), ``R = I`` and every point maps to ``mean(dst)``.
    """
    src = torch.as_tensor(src).to("cpu", _DT)
    dst = torch.as_tensor(dst).to("cpu", _DT)
    if src.ndim != 2 or src.shape != dst.shape or src.shape[0] < 1:
        raise ValueError(f"umeyama needs src, dst of the same shape (N, D), got "
                         f"{tuple(src.shape)} and {tuple(dst.shape)}")
    if not (torch.isfinite(src).all() and torch.isfinite(dst).all()):
        raise ValueError("umeyama: src or dst contains NaN or infinite values")
    n, d = src.shape
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = (xs**2).sum() / n
    if var_s <= 1e-300:
        s = torch.tensor(0.0 if with_scale else 1.0, dtype=_DT)
        return s, torch.eye(d, dtype=_DT), mu_d - s * mu_s
    cov = xd.T @ xs / n  # (D, D): sum dst_c src_c^T / n
    U, S, Vh = torch.linalg.svd(cov)
    sign = torch.ones(d, dtype=_DT)
    if torch.det(U) * torch.det(Vh) < 0:
        sign[-1] = -1.0
    R = U @ torch.diag(sign) @ Vh
    s = (S * sign).sum() / var_s if with_scale else torch.tensor(1.0, dtype=_DT)
    return s, R, mu_d - s * (R @ mu_s)


def rotation_mean(R: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Chordal L2 mean of rotations ``(M, 3, 3)``: the rotation closest (Frobenius) to their
    weighted sum (SVD projection with the reflection guard)."""
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    if len(R) == 0:
        raise ValueError("rotation_mean needs at least one rotation")
    w = np.ones(len(R)) if weights is None else np.asarray(weights, dtype=np.float64)
    U, _, Vt = np.linalg.svd(np.einsum("m,mij->ij", w, R))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    return U @ D @ Vt


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Geodesic angle in degrees of rotation matrices ``(..., 3, 3)``, shape ``(...)``:
    ``arccos((trace R - 1) / 2)``, the cosine clipped to [-1, 1] against rounding. The angle
    between two rotations ``A`` and ``B`` is ``rotation_angle_deg(A @ B.T)``."""
    R = np.asarray(R, dtype=np.float64)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


@dataclass
class Similarity:
    """``world_dst = s * Q @ world_src + d``: ``s`` float, ``Q (3, 3)``, ``d (3,)``."""

    s: float
    Q: np.ndarray
    d: np.ndarray


def _centres(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return -np.einsum("nji,nj->ni", R, t)


def align_poses(R_src: np.ndarray, t_src: np.ndarray, R_dst: np.ndarray, t_dst: np.ndarray
                ) -> Similarity:
    """Similarity carrying the ``M >= 1`` source poses onto the destination poses.

    ``Q``: chordal mean of ``R_dst_i^T R_src_i``; ``s, d``: least squares of
    ``C_dst ~ s Q C_src + d`` with ``Q`` fixed. With one camera, or when the source centres
    coincide, or the fitted scale is not positive, ``s`` is the ratio of the centres' spreads
    about their means (1 when either spread is zero).
    """
    R_src = np.asarray(R_src, np.float64).reshape(-1, 3, 3)
    R_dst = np.asarray(R_dst, np.float64).reshape(-1, 3, 3)
    t_src = np.asarray(t_src, np.float64).reshape(-1, 3)
    t_dst = np.asarray(t_dst, np.float64).reshape(-1, 3)
    if not len(R_src) == len(R_dst) == len(t_src) == len(t_dst) >= 1:
        raise ValueError(f"align_poses needs M >= 1 corresponding poses, got {len(R_src)}, "
                         f"{len(t_src)}, {len(R_dst)}, {len(t_dst)}")
    Q = rotation_mean(np.einsum("nji,njk->nik", R_dst, R_src))
    a = _centres(R_src, t_src) @ Q.T
    b = _centres(R_dst, t_dst)
    ac, bc = a - a.mean(0), b - b.mean(0)
    var_a = float((ac**2).sum())
    s = float((ac * bc).sum()) / var_a if var_a > 1e-18 else 0.0
    if not s > 0:
        spread_a, spread_b = np.sqrt(var_a), np.sqrt(float((bc**2).sum()))
        s = spread_b / spread_a if spread_a > 1e-9 and spread_b > 1e-9 else 1.0
    return Similarity(s, Q, b.mean(0) - s * a.mean(0))


def apply_similarity(sim: Similarity, R: np.ndarray, t: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Poses ``(M, 3, 3), (M, 3)`` of the source world expressed in the destination world:
    ``R' = R Q^T``, ``C' = s Q C + d``, ``t' = -R' C'``."""
    R = np.asarray(R, np.float64).reshape(-1, 3, 3)
    t = np.asarray(t, np.float64).reshape(-1, 3)
    R2 = R @ sim.Q.T
    C2 = sim.s * _centres(R, t) @ sim.Q.T + sim.d
    return R2, -np.einsum("nij,nj->ni", R2, C2)
