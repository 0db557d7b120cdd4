"""Consensus of K pose hypotheses: every hypothesis aligned onto the medoid, then averaged.

A stochastic method (QuacamFM, QuacamFM-lerp, Diffusion) gives K samples of the cameras of
one item; each sample carries its own sampling error. The consensus is their average, taken
in a common world frame:

1. **Medoid** ``m`` of the K hypotheses (:func:`quacamfm.inference.uncertainty.
   hypothesis_uncertainty`: the hypothesis with the lowest mean relative-rotation distance
   to the others). Needs no ground truth.
2. **Inliers**: hypotheses whose mean relative-rotation distance to the medoid is at most
   ``trim`` times the median of those distances (``trim=None`` keeps all). This keeps a
   hypothesis that went to another mode (a symmetric object's flipped solution) out of the
   mean.
3. **World alignment** of every inlier onto the medoid (hypotheses may live in different
   world frames and scales, e.g. a flow's canonical frame or a COLMAP model): the world
   rotation ``W_k = argmin_W sum_i ||R^k_i W - R^m_i||_F^2 = SO3-projection(sum_i
   R^k_i^T R^m_i)`` from the rotations alone, then the scale ``a_k`` and offset ``b_k`` of
   the camera centres given that rotation (least squares, ``C^m_i ~ a_k W_k^T C^k_i + b_k``).
   A hypothesis whose fitted scale is not positive is left out.
4. **Mean** per camera over the inliers where it is valid: the rotation is the chordal L2
   mean (the SO(3) projection of the mean of the aligned matrices ``R^k_i W_k``), the centre
   the mean of the aligned centres; ``t = -R C``.

Poses are OpenCV ``cam_from_world``: ``R (K, N, 3, 3)``, ``t (K, N, 3)``; the result is in
the medoid's world frame. With K = 1 the consensus is that hypothesis.

:func:`consensus_pose` is the API; :func:`consensus_prediction` returns K hypotheses with the
consensus first (then the medoid and the other hypotheses, the last one dropped to keep K), so
the eval harness' ``"first"`` selection reports the consensus of K (the ``consensus:`` wrapper
of :mod:`quacamfm.inference.wrappers`).
"""

from __future__ import annotations

from dataclasses import dataclass

import roma
import torch

from quacamfm.geometry.cameras import camera_centres

from .predictor import Prediction
from .uncertainty import camera_spread, hypothesis_distances, medoid_index

__all__ = ["Consensus", "consensus_pose", "consensus_prediction", "DEFAULT_TRIM"]

#: default inlier rule: mean relative-rotation distance to the medoid <= 1.5 x the median
DEFAULT_TRIM = 1.5


@dataclass
class Consensus:
    """Result of :func:`consensus_pose` (float64 tensors, the medoid's world frame)."""

    R_cam_from_world: torch.Tensor  # (N, 3, 3)
    t_cam_from_world: torch.Tensor  # (N, 3)
    valid: torch.Tensor  # (N,) bool: valid in at least one averaged hypothesis
    medoid: int  # index of the medoid among the K inputs
    used: torch.Tensor  # (K,) bool: hypotheses in the mean
    spread_deg: torch.Tensor  # (N,) each camera's spread around the medoid (degrees)


def _check(R: torch.Tensor, t: torch.Tensor, valid: torch.Tensor | None):
    R = torch.as_tensor(R)
    t = torch.as_tensor(t)
    if R.ndim != 4 or R.shape[-2:] != (3, 3) or R.shape[0] < 1 or R.shape[1] < 1:
        raise ValueError(f"R must have shape (K, N, 3, 3) with K, N >= 1, got {tuple(R.shape)}")
    K, N = R.shape[:2]
    if tuple(t.shape) != (K, N, 3):
        raise ValueError(f"t must have shape ({K}, {N}, 3) like R, got {tuple(t.shape)}")
    if valid is None:
        valid = torch.ones(K, N, dtype=torch.bool)
    valid = torch.as_tensor(valid, dtype=torch.bool)
    if tuple(valid.shape) != (K, N):
        raise ValueError(f"valid must have shape ({K}, {N}), got {tuple(valid.shape)}")
    R = R.to("cpu", torch.float64)
    t = t.to("cpu", torch.float64)
    # a non-finite camera counts as missing (it is never averaged)
    valid = valid & torch.isfinite(R).flatten(2).all(-1) & torch.isfinite(t).all(-1)
    return R, t, valid


def consensus_pose(
    R: torch.Tensor,
    t: torch.Tensor,
    valid: torch.Tensor | None = None,
    trim: float | None = DEFAULT_TRIM,
) -> Consensus:
    """Consensus of K hypotheses of the same N cameras (see the module docstring).

    Args:
        R: ``(K, N, 3, 3)`` cam_from_world rotations (OpenCV).
        t: ``(K, N, 3)`` cam_from_world translations.
        valid: optional ``(K, N)`` bool; ``False`` (and non-finite poses) are left out of
            the mean of that camera.
        trim: inlier factor (> 0), or ``None`` to average every hypothesis.

    Returns:
        :class:`Consensus` in the medoid's world frame.
    """
    if trim is not None and not trim > 0:
        raise ValueError(f"trim must be > 0 or None, got {trim!r}")
    R, t, valid = _check(R, t, valid)
    K, N = R.shape[:2]
    eye = torch.eye(3, dtype=R.dtype).expand_as(R)
    # missing cameras: identity / zero placeholders (never averaged; they keep NaN out)
    R = torch.where(valid[..., None, None], R, eye)
    t = torch.where(valid[..., None], t, 0.0)
    D = hypothesis_distances(R)  # (K, K) degrees
    m = medoid_index(D)
    spread = camera_spread(R, m)
    used = valid.any(-1).clone()
    used[m] = True
    if trim is not None and K > 2:
        d = D[m].clone()
        others = torch.arange(K) != m
        used &= d <= trim * d[others].median()
        used[m] = True

    C = camera_centres(R, t)
    R_sum = torch.zeros(N, 3, 3, dtype=R.dtype)
    C_sum = torch.zeros(N, 3, dtype=R.dtype)
    count = torch.zeros(N, dtype=R.dtype)
    for k in range(K):
        if not used[k]:
            continue
        both = valid[k] & valid[m]
        if k == m:
            W, a, b = torch.eye(3, dtype=R.dtype), 1.0, torch.zeros(3, dtype=R.dtype)
        else:
            if int(both.sum()) < 2:  # too few common cameras to place it in the medoid's frame
                used[k] = False
                continue
            W = roma.special_procrustes((R[k, both].transpose(-1, -2) @ R[m, both]).sum(0))
            Y = C[k, both] @ W  # rows: W^T C^k_i
            Cm = C[m, both]
            Yc, Cmc = Y - Y.mean(0), Cm - Cm.mean(0)
            var = (Yc**2).sum()
            a = float((Yc * Cmc).sum() / var) if var > 1e-300 else 0.0
            if not a > 0:
                used[k] = False
                continue
            b = Cm.mean(0) - a * Y.mean(0)
        w = valid[k].to(R.dtype)
        R_sum += w[:, None, None] * (R[k] @ W)
        C_sum += w[:, None] * (a * C[k] @ W + b)
        count += w
    ok = count > 0
    R_out = torch.where(ok[:, None, None], roma.special_procrustes(
        torch.where(ok[:, None, None], R_sum, eye[0])), torch.full_like(eye[0], float("nan")))
    C_out = C_sum / count.clamp_min(1.0)[:, None]
    t_out = torch.where(ok[:, None], -(R_out @ C_out[..., None])[..., 0],
                        torch.full_like(C_out, float("nan")))
    return Consensus(R_out, t_out, ok, m, used, spread)


def consensus_prediction(pred: Prediction, trim: float | None = DEFAULT_TRIM) -> Prediction:
    """A :class:`~quacamfm.inference.predictor.Prediction` of K hypotheses with the
    consensus at index 0, the medoid at 1 and the other hypotheses after it in their order
    (the last one dropped, to keep K). ``extra`` gains ``"consensus_medoid_index"``,
    ``"consensus_used"`` (K bools) and ``"spread_deg"`` (N floats, each camera's spread around
    the medoid, :func:`~quacamfm.inference.uncertainty.hypothesis_uncertainty`). A recorded path
    is kept: the consensus gets the medoid's path, its last state the consensus. With K = 1 the
    prediction is returned unchanged."""
    K = pred.num_hypotheses
    if K == 1:
        return pred
    c = consensus_pose(pred.R_cam_from_world, pred.t_cam_from_world, pred.valid, trim)
    dtype = pred.R_cam_from_world.dtype
    order = [c.medoid] + [k for k in range(K) if k != c.medoid]
    order = order[: K - 1]
    R = torch.cat([c.R_cam_from_world.to(dtype)[None], pred.R_cam_from_world[order]])
    t = torch.cat([c.t_cam_from_world.to(dtype)[None], pred.t_cam_from_world[order]])
    v = torch.cat([c.valid[None], pred.valid[order]])
    extra = dict(pred.extra) | {"consensus_medoid_index": c.medoid,
                                "consensus_used": c.used.tolist(),
                                "spread_deg": c.spread_deg.tolist()}
    R_traj = t_traj = None
    if pred.R_traj is not None:
        R_traj = torch.cat([pred.R_traj[:, [c.medoid]], pred.R_traj[:, order]], 1)
        t_traj = torch.cat([pred.t_traj[:, [c.medoid]], pred.t_traj[:, order]], 1)
        R_traj[-1, 0], t_traj[-1, 0] = R[0], t[0]
    return Prediction(R, t, v, extra, R_traj, t_traj)
