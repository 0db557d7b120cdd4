"""Two-view geometry of the matched pairs, through pycolmap, stored in the workspace database.

:func:`verify_pairs` runs ``pycolmap.geometric_verification`` (RANSAC on E, F and H; the
pair's configuration says which model explains the matches) and reads back every pair with
at least ``min_inliers`` inliers as a :class:`PairGeometry` with its relative pose
``cam_j_from_cam_i`` (decomposed from E, or from F with the current intrinsics).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from quacamfm.matching import require

from .workspace import Workspace

__all__ = ["PairGeometry", "verify_pairs", "refit_uncalibrated", "POSE_CONFIGS"]

#: configurations whose relative pose is meaningful (E or F with a baseline; PLANAR is a
#: plane seen with a baseline; PANORAMIC / PLANAR_OR_PANORAMIC may be pure rotation)
POSE_CONFIGS = ("CALIBRATED", "UNCALIBRATED", "PLANAR")


@dataclass
class PairGeometry:
    """Verified geometry of images ``i < j`` (input indices).

    Attributes:
        config: COLMAP's configuration name (``"CALIBRATED"``, ``"UNCALIBRATED"``, ...).
        num_inliers: inlier matches.
        F: ``(3, 3)`` fundamental matrix, ``x_j^T F x_i = 0`` (pixels), or ``None``.
        R_j_from_i, t_j_from_i: relative pose (unit translation), or ``None``.
        tri_angle_deg: median triangulation angle of the inliers (COLMAP), degrees.
        inlier_matches: ``(num_inliers, 2)`` keypoint indices ``[idx_i, idx_j]``.
    """

    i: int
    j: int
    config: str
    num_inliers: int
    F: np.ndarray | None
    R_j_from_i: np.ndarray | None
    t_j_from_i: np.ndarray | None
    tri_angle_deg: float
    inlier_matches: np.ndarray | None = None


def verify_pairs(ws: Workspace, min_inliers: int = 15, ransac_max_error: float = 4.0,
                 num_threads: int = 1, seed: int = 0) -> list[PairGeometry]:
    """(Re)run two-view verification on all matched pairs of ``ws`` (clears earlier results)."""
    pycolmap = require("pycolmap", extra="matching")
    ws.db.clear_two_view_geometries()
    opts = pycolmap.TwoViewGeometryOptions()
    opts.min_num_inliers = int(min_inliers)
    opts.compute_relative_pose = True
    opts.ransac.max_error = float(ransac_max_error)
    opts.ransac.random_seed = int(seed)
    opts.detect_watermark = False  # object photos often have static borders; not watermarks
    ver = pycolmap.GeometricVerifierOptions()
    ver.num_threads = int(num_threads)
    ws.db.close()
    try:
        pycolmap.geometric_verification(ws.database_path, verifier_options=ver,
                                        two_view_geometry_options=opts)
    finally:
        ws.db = pycolmap.Database.open(ws.database_path)
    index = {iid: k for k, iid in enumerate(ws.image_ids)}
    out = []
    ids, geoms = ws.db.read_two_view_geometries()
    for pid, g in zip(ids, geoms, strict=True):
        a, b = pycolmap.pair_id_to_image_pair(pid)
        n_in = len(g.inlier_matches)
        if n_in < min_inliers:
            continue
        i, j = index[int(a)], index[int(b)]
        R = t = None
        pose: Any = g.cam2_from_cam1
        if pose is not None and _config_name(g) in POSE_CONFIGS:
            R, t = _unit_pose(pose)
        F = None if g.F is None else np.asarray(g.F, dtype=np.float64)
        inl = np.asarray(g.inlier_matches, dtype=np.int64).reshape(-1, 2)
        if i > j:  # store as i < j
            i, j = j, i
            F = None if F is None else F.T
            inl = inl[:, ::-1]
            if R is not None:
                R, t = R.T, -R.T @ t
        out.append(PairGeometry(i, j, _config_name(g), n_in, F, R, t, float(g.tri_angle), inl))
    return sorted(out, key=lambda p: (p.i, p.j))


def _unit_pose(pose: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``(R, t / |t|)`` of a pycolmap ``Rigid3d``; ``(None, None)`` without a finite rotation
    and a baseline."""
    R = np.asarray(pose.rotation.matrix(), dtype=np.float64)
    t = np.asarray(pose.translation, dtype=np.float64)
    norm = np.linalg.norm(t)
    if not (np.isfinite(R).all() and np.isfinite(norm) and norm > 0):
        return None, None
    return R, t / norm


def ransac_options(max_error: float, seed: int, max_trials: int | None = None) -> Any:
    """pycolmap ``RANSACOptions`` with this threshold (pixels) and seed; ``max_trials``
    ``None`` keeps pycolmap's default number of trials."""
    pycolmap = require("pycolmap", extra="matching")
    opts = pycolmap.RANSACOptions()
    opts.max_error = float(max_error)
    opts.random_seed = int(seed)
    if max_trials is not None:
        opts.max_num_trials = int(max_trials)
    return opts


def _config_name(g: Any) -> str:
    import pycolmap

    return pycolmap.TwoViewGeometryConfiguration(int(g.config)).name


def refit_uncalibrated(ws: Workspace, pairs: list[PairGeometry], features: Any,
                       trusted: list[bool], max_error: float = 4.0, seed: int = 0) -> int:
    """Re-estimate, in place, the relative pose of ``UNCALIBRATED`` pairs whose two cameras
    have trusted intrinsics (given, EXIF or self-calibrated; ``trusted`` per image).

    COLMAP calls a pair ``UNCALIBRATED`` when an essential matrix explains fewer than 95% of the
    fundamental matrix's inliers, and then takes its pose from ``K_j^T F K_i``: an F fitted
    without the calibration constraint, which on noisy matches can be far from any rotation
    the calibrated model would give. With intrinsics to trust, the pose is estimated with them
    (pycolmap LO-RANSAC on the tangent Sampson error over the pair's inliers, no final
    refinement); returns the number of pairs re-estimated. The mapper is unaffected (it
    estimates its own).
    """
    pycolmap = require("pycolmap", extra="matching")
    opts = ransac_options(max_error, seed)
    done = 0
    for p in pairs:
        if p.config != "UNCALIBRATED" or p.inlier_matches is None:
            continue
        if not (trusted[p.i] and trusted[p.j]):
            continue
        a = np.asarray(features[p.i].keypoints, np.float64)[p.inlier_matches[:, 0]]
        b = np.asarray(features[p.j].keypoints, np.float64)[p.inlier_matches[:, 1]]
        res = pycolmap.estimate_relative_pose(ws.camera(p.i), a, ws.camera(p.j), b, opts)
        if res is None:
            continue
        R, t = _unit_pose(res["cam2_from_cam1"])
        if R is None:
            continue
        p.R_j_from_i, p.t_j_from_i = R, t
        done += 1
    return done
