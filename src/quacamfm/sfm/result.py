"""What :func:`quacamfm.sfm.reconstruct` returns, and its options."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["SfmOptions", "SfmResult", "Provenance"]


class Provenance:
    """Where a camera's pose comes from.

    * ``GEOMETRY`` -- registered by the mapper (bundle adjusted with 3-D points);
    * ``TWO_VIEW`` -- from verified two-view geometry with an already posed camera (rotation
      and translation direction from the matches; the baseline length from the prior when
      there is one);
    * ``FLOW`` -- no geometric link: the prior pose, aligned onto the posed cameras by a
      similarity (or used as it is when no camera is posed by geometry);
    * ``NONE`` -- no pose (no geometry and no prior); ``valid`` is False.
    """

    GEOMETRY, TWO_VIEW, FLOW, NONE = "geometry", "two-view", "flow", "none"


@dataclass
class SfmOptions:
    """Settings of :func:`quacamfm.sfm.reconstruct` (defaults and their reasons in the docs).

    Attributes:
        mapper: ``"incremental"`` (COLMAP's incremental mapper) or ``"global"`` (GLOMAP:
            rotation averaging + global positioning + bundle adjustment).
        camera_model: COLMAP model for estimated intrinsics.
        focal_guess: focal length guess in units of the longer image side (COLMAP's 1.2)
            where neither EXIF nor the caller gives it.
        self_calibrate: estimate a shared focal-length ratio from the verified matches where
            no focal is known (:mod:`quacamfm.sfm.calibration`).
        calibrate_by_cycles: where the essential-matrix inlier counts do not decide the focal
            ratio, let the rotation cycles of view triplets decide
            (:func:`quacamfm.sfm.calibration.estimate_focal_ratio_cycles`). Off by default: on
            the rendered validation set (``benchmarks/sfm_synthetic.py``, N = 3) it decided in
            8-15% of the runs and moved AUC@30 by -1.4 (XFeat) and +1.8 (SIFT) points.
        refit_uncalibrated: re-estimate the relative pose of COLMAP ``UNCALIBRATED`` pairs
            with the intrinsics where those are trusted (given, EXIF, self-calibrated), for
            two-view placement (:func:`quacamfm.sfm.verify.refit_uncalibrated`). Off by
            default: with the true intrinsics given it moved AUC@30 on the same set by +0.7
            (XFeat) and +0.3 (SIFT) points, within the noise of 72 runs.
        refine_intrinsics: let bundle adjustment refine estimated focal lengths (never given
            ones).
        drop_uncalibrated: where every focal length is known (given, EXIF or
            self-calibrated), drop pairs whose inliers an essential matrix does not explain
            (COLMAP's ``UNCALIBRATED``: E explains under 95% of F's inliers) -- on real photos
            these were wide-baseline pairs matched on repeated texture.
        min_inliers: inlier matches for a pair to count as verified (COLMAP's 15).
        ransac_max_error: RANSAC threshold in full-resolution pixels (COLMAP's 4).
        init_min_tri_angle: triangulation angle of the mapper's initial pair, degrees.
        exhaustive_max, neighbours, prior_neighbours: pair selection
            (:func:`quacamfm.matching.select_pairs`): all pairs up to 12 images (66 pairs),
            beyond that 6 retrieval partners per image; no pairs from the prior's viewing
            directions by default (``prior_neighbours = 0``): on real photos the flow is near
            chance, so its pairs would be random pairs, matched at a cost.
        num_threads, seed: COLMAP's.
    """

    mapper: str = "incremental"
    camera_model: str = "SIMPLE_RADIAL"
    focal_guess: float = 1.2
    self_calibrate: bool = True
    calibrate_by_cycles: bool = False
    refit_uncalibrated: bool = False
    refine_intrinsics: bool = True
    drop_uncalibrated: bool = False
    min_inliers: int = 15
    ransac_max_error: float = 4.0
    init_min_tri_angle: float = 16.0
    exhaustive_max: int = 12
    neighbours: int = 6
    prior_neighbours: int = 0
    num_threads: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mapper not in ("incremental", "global"):
            raise ValueError(f"SfmOptions.mapper must be 'incremental' or 'global', "
                             f"got {self.mapper!r}")


@dataclass
class SfmResult:
    """Cameras of one reconstruction, in input order (N cameras).

    Attributes:
        R_cam_from_world: ``(N, 3, 3)`` float64, OpenCV ``cam_from_world`` (identity where
            ``valid`` is False).
        t_cam_from_world: ``(N, 3)`` float64.
        focal_px: ``(N, 2)`` (fx, fy), full-resolution pixels.
        principal_px: ``(N, 2)`` (cx, cy).
        image_hw: ``(N, 2)`` (H, W).
        valid: ``(N,)`` bool: the camera has a pose.
        provenance: N strings, :class:`Provenance` values.
        intrinsics_source: N strings: ``"given"``, ``"exif"``, ``"self-calibrated"``,
            ``"guess"`` (and ``"+ba"`` appended where bundle adjustment refined it).
        num_inliers: ``(N,)`` int: verified inlier matches summed over the camera's pairs.
        num_points: ``(N,)`` int: 3-D points the camera observes in the reconstruction.
        reproj_error_px: ``(N,)`` mean reprojection error of those points (NaN if none).
        info: timings and counts (JSON-able).
    """

    R_cam_from_world: np.ndarray
    t_cam_from_world: np.ndarray
    focal_px: np.ndarray
    principal_px: np.ndarray
    image_hw: np.ndarray
    valid: np.ndarray
    provenance: list[str]
    intrinsics_source: list[str]
    num_inliers: np.ndarray
    num_points: np.ndarray
    reproj_error_px: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def num_cameras(self) -> int:
        return int(len(self.valid))

    def counts(self) -> dict[str, int]:
        """How many cameras have each provenance."""
        return {p: self.provenance.count(p) for p in
                (Provenance.GEOMETRY, Provenance.TWO_VIEW, Provenance.FLOW, Provenance.NONE)}

    def per_camera(self) -> list[dict[str, Any]]:
        """JSON-able per-camera records (for exports and the viewer)."""
        out = []
        for k in range(self.num_cameras):
            e = float(self.reproj_error_px[k])
            out.append({"provenance": self.provenance[k], "valid": bool(self.valid[k]),
                        "intrinsics": self.intrinsics_source[k],
                        "num_inliers": int(self.num_inliers[k]),
                        "num_points": int(self.num_points[k]),
                        "reproj_error_px": None if not np.isfinite(e) else e,
                        "focal_px": [float(v) for v in self.focal_px[k]]})
        return out
