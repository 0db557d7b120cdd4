"""Poses for the cameras the mapper did not register.

1. :func:`place_two_view` -- a camera with verified two-view geometry to posed cameras gets
   its rotation from the relative rotations (chordal mean, weighted by inliers) and its centre
   from the relative translation directions: the least-squares intersection of the rays from
   the posed cameras when there are two or more, else one ray with the baseline length taken
   from the prior poses (aligned by a similarity) or, without a prior, the median distance
   between posed cameras. With no posed camera at all (the mapper failed, as it does with
   2-3 views), the pair with the most inliers starts: its first camera at the origin, the
   second along the relative pose.
2. :func:`place_by_prior` -- every camera still without a pose gets its prior pose carried by
   the similarity that aligns the prior onto the posed cameras
   (:func:`quacamfm.geometry.alignment.align_poses`); with no posed camera, the prior itself.

Poses are OpenCV ``cam_from_world``; arrays float64.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from quacamfm.geometry.alignment import (
    Similarity,
    align_poses,
    apply_similarity,
    rotation_angle_deg,
    rotation_mean,
)

from .verify import PairGeometry

__all__ = ["place_two_view", "place_by_prior", "prior_similarity", "prior_agrees"]


def _centre(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    return -R.T @ t


def prior_similarity(posed: np.ndarray, R: np.ndarray, t: np.ndarray,
                     prior_R: np.ndarray, prior_t: np.ndarray) -> Similarity | None:
    """Similarity carrying the prior onto the posed cameras (``None`` if none is posed)."""
    idx = np.flatnonzero(posed)
    if len(idx) == 0:
        return None
    return align_poses(prior_R[idx], prior_t[idx], R[idx], t[idx])


def prior_agrees(R: np.ndarray, posed: np.ndarray, prior_R: np.ndarray,
                 max_median_deg: float = 15.0) -> bool:
    """Whether the prior's rotations agree with the geometry on the posed cameras: after the
    best common rotation, the median angle between prior and geometric rotations is below
    ``max_median_deg`` (at least two posed cameras). The prior's baseline lengths are used for
    two-view placement only then: on real photos the flow's poses can be near chance."""
    idx = np.flatnonzero(posed)
    if len(idx) < 2:
        return False
    Q = rotation_mean(np.einsum("nji,njk->nik", R[idx], prior_R[idx]))
    angles = rotation_angle_deg((prior_R[idx] @ Q.T) @ R[idx].transpose(0, 2, 1))
    return bool(np.median(angles) < max_median_deg)


def _links(pairs: Sequence[PairGeometry], k: int, posed: np.ndarray, min_inliers: int
           ) -> list[tuple[int, np.ndarray, np.ndarray, int]]:
    """``(a, R_k_from_a, t_k_from_a unit, inliers)`` for posed partners ``a`` of ``k``."""
    out = []
    for p in pairs:
        if p.R_j_from_i is None or p.num_inliers < min_inliers:
            continue
        if p.j == k and posed[p.i]:
            out.append((p.i, p.R_j_from_i, p.t_j_from_i, p.num_inliers))
        elif p.i == k and posed[p.j]:
            R_ik = p.R_j_from_i.T
            out.append((p.j, R_ik, -R_ik @ p.t_j_from_i, p.num_inliers))
    return out


def _ray_intersection(origins: np.ndarray, dirs: np.ndarray, w: np.ndarray) -> np.ndarray | None:
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for o, u, wk in zip(origins, dirs, w, strict=True):
        P = np.eye(3) - np.outer(u, u)
        A += wk * P
        b += wk * P @ o
    if np.linalg.cond(A) > 1e6:  # near-parallel rays: the point is not determined
        return None
    X = np.linalg.solve(A, b)
    if any((X - o) @ u <= 0 for o, u in zip(origins, dirs, strict=True)):
        return None  # behind a posed camera's ray: inconsistent directions
    return X


def _consistent(links: list, R: np.ndarray, max_deg: float) -> list:
    """The links whose rotation estimate for the new camera is within ``max_deg`` of the
    estimate of the link with the most inliers."""
    best = max(links, key=lambda x: x[3])
    R_best = best[1] @ R[best[0]]
    out = []
    for a, Rka, tka, w in links:
        if rotation_angle_deg((Rka @ R[a]) @ R_best.T) <= max_deg:
            out.append((a, Rka, tka, w))
    return out


def place_two_view(R: np.ndarray, t: np.ndarray, posed: np.ndarray,
                   pairs: Sequence[PairGeometry], prior: tuple[np.ndarray, np.ndarray] | None,
                   min_inliers: int = 30, start_min_inliers: int = 100,
                   max_disagreement_deg: float = 10.0) -> np.ndarray:
    """Pose cameras through two-view geometry, in place (module docstring); returns the
    ``(N,)`` bool mask of the cameras it posed.

    Args:
        min_inliers: inliers of a pair to pose a camera from it (30: COLMAP registers an image
            from no fewer 2D-3D inliers, ``abs_pose_min_num_inliers``).
        start_min_inliers: inliers of the starting pair when nothing is posed (100: COLMAP's
            ``init_min_num_inliers`` for its initial pair).
        max_disagreement_deg: links whose rotation for the new camera differs more than this
            from the strongest link's are left out (a wrong pair, e.g. repeated texture).
    """
    n = len(posed)
    new = np.zeros(n, dtype=bool)
    if not posed.any():
        cands = [p for p in pairs if p.R_j_from_i is not None
                 and p.num_inliers >= start_min_inliers]
        if not cands:
            return new
        p = max(cands, key=lambda q: q.num_inliers)
        base = 1.0
        if prior is not None:
            ci = _centre(prior[0][p.i], prior[1][p.i])
            cj = _centre(prior[0][p.j], prior[1][p.j])
            base = float(np.linalg.norm(ci - cj)) or 1.0
        R[p.i], t[p.i] = np.eye(3), np.zeros(3)
        R[p.j], t[p.j] = p.R_j_from_i, p.t_j_from_i * base
        posed[[p.i, p.j]] = True
        new[[p.i, p.j]] = True
    while True:
        best = None
        for k in np.flatnonzero(~posed):
            links = _links(pairs, int(k), posed, min_inliers)
            if links and (best is None or sum(x[3] for x in links) > best[1]):
                best = (int(k), sum(x[3] for x in links), links)
        if best is None:
            return new
        k, _, links = best
        links = _consistent(links, R, max_disagreement_deg)
        w = np.array([x[3] for x in links], dtype=np.float64)
        Rk = rotation_mean(np.stack([Rka @ R[a] for a, Rka, _, _ in links]), w)
        origins = np.stack([_centre(R[a], t[a]) for a, _, _, _ in links])
        dirs = np.stack([-Rk.T @ tka for _, _, tka, _ in links])
        C = _ray_intersection(origins, dirs, w) if len(links) >= 2 else None
        if C is None:
            j = int(np.argmax(w))
            C = origins[j] + _baseline(links[j][0], k, R, t, posed, prior) * dirs[j]
        R[k], t[k] = Rk, -Rk @ C
        posed[k] = new[k] = True


def _baseline(a: int, k: int, R: np.ndarray, t: np.ndarray, posed: np.ndarray,
              prior: tuple[np.ndarray, np.ndarray] | None) -> float:
    """Length of the baseline a -> k in the current world."""
    idx = np.flatnonzero(posed)
    if prior is not None and len(idx) >= 2:
        sim = align_poses(prior[0][idx], prior[1][idx], R[idx], t[idx])
        d = np.linalg.norm(_centre(prior[0][a], prior[1][a]) - _centre(prior[0][k], prior[1][k]))
        return float(sim.s * d) or 1.0
    if len(idx) >= 2:
        C = np.stack([_centre(R[i], t[i]) for i in idx])
        d = np.linalg.norm(C[:, None] - C[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        return float(np.median(d.min(axis=1))) or 1.0
    return 1.0


def place_by_prior(R: np.ndarray, t: np.ndarray, posed: np.ndarray, prior_R: np.ndarray,
                   prior_t: np.ndarray) -> np.ndarray:
    """Give every unposed camera its aligned prior pose, in place; returns the mask of the
    cameras placed."""
    todo = ~posed
    if not todo.any():
        return todo
    sim = prior_similarity(posed, R, t, prior_R, prior_t)
    if sim is None:
        R[todo], t[todo] = prior_R[todo], prior_t[todo]
    else:
        R[todo], t[todo] = apply_similarity(sim, prior_R[todo], prior_t[todo])
    posed[todo] = True
    return todo
