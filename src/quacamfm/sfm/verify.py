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

__all__ = ["PairGeometry", "verify_pairs", "POSE_CONFIGS"]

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
            R = np.asarray(pose.rotation.matrix(), dtype=np.float64)
            t = np.asarray(pose.translation, dtype=np.float64)
            norm = np.linalg.norm(t)
            t = t / norm if norm > 0 else None
            R = R if t is not None else None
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


def _config_name(g: Any) -> str:
    import pycolmap

    return pycolmap.TwoViewGeometryConfiguration(int(g.config)).name
