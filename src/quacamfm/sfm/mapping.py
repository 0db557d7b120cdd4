"""Run a pycolmap mapper on the workspace database and read the largest reconstruction.

* ``"incremental"``: ``pycolmap.incremental_mapping`` (COLMAP's incremental mapper: initial
  pair, absolute registration, triangulation, local and global bundle adjustment);
* ``"global"``: ``pycolmap.global_mapping`` (GLOMAP: rotation averaging, global positioning,
  bundle adjustment).

The largest model (most registered images) is read into a :class:`MappedCameras`: poses,
refined intrinsics, the number of 3-D points each image observes and their mean reprojection
error. A mapper that fails returns an empty result, never an exception.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from quacamfm.matching import require

from .workspace import Workspace

__all__ = ["MappedCameras", "run_mapper"]

log = logging.getLogger(__name__)


@dataclass
class MappedCameras:
    """Per input image (N): ``registered (N,) bool``, ``R (N, 3, 3)``, ``t (N, 3)``,
    ``focal_px (N, 2)``, ``principal_px (N, 2)``, ``num_points (N,)``, ``reproj_error_px
    (N,)``; ``num_models``: reconstructions the mapper returned; ``num_points3D``."""

    registered: np.ndarray
    R: np.ndarray
    t: np.ndarray
    focal_px: np.ndarray
    principal_px: np.ndarray
    num_points: np.ndarray
    reproj_error_px: np.ndarray
    num_models: int
    num_points3D: int

    @classmethod
    def empty(cls, n: int, focal_px: np.ndarray, principal_px: np.ndarray) -> MappedCameras:
        return cls(np.zeros(n, bool), np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)),
                   focal_px.copy(), principal_px.copy(), np.zeros(n, np.int64),
                   np.full(n, np.nan), 0, 0)


def camera_intrinsics(cam: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(fx, fy), (cx, cy)`` of a pycolmap camera."""
    p = np.asarray(cam.params, dtype=np.float64)
    fi = cam.focal_length_idxs()
    ci = cam.principal_point_idxs()
    f = np.array([p[fi[0]], p[fi[-1]]])
    return f, np.array([p[ci[0]], p[ci[1]]])


def _incremental_options(pycolmap: Any, opts: Any, n: int) -> Any:
    o = pycolmap.IncrementalPipelineOptions()
    o.num_threads = int(opts.num_threads)
    o.random_seed = int(opts.seed)
    o.min_model_size = 2 if n < 10 else 3
    o.min_num_matches = int(opts.min_inliers)
    o.extract_colors = False
    o.multiple_models = True
    o.mapper.init_min_tri_angle = float(opts.init_min_tri_angle)
    # focal lengths outside 0.3-3 x the longer side (fields of view of about 160-19 degrees)
    # are bogus: COLMAP then drops the image (its default range is 0.1-10)
    for holder in (o, o.mapper, o.triangulation):
        holder.min_focal_length_ratio, holder.max_focal_length_ratio = 0.3, 3.0
    o.mapper.num_threads = int(opts.num_threads)
    o.mapper.random_seed = int(opts.seed)
    o.triangulation.random_seed = int(opts.seed)
    refine = bool(opts.refine_intrinsics)
    o.ba_refine_focal_length = refine
    o.ba_refine_extra_params = refine
    o.mapper.abs_pose_refine_focal_length = refine
    o.mapper.abs_pose_refine_extra_params = refine
    return o


def _global_options(pycolmap: Any, opts: Any, n: int) -> Any:
    o = pycolmap.GlobalPipelineOptions()
    o.num_threads = int(opts.num_threads)
    o.random_seed = int(opts.seed)
    o.min_num_matches = int(opts.min_inliers)
    o.min_model_size = 2
    o.mapper.num_threads = int(opts.num_threads)
    o.mapper.random_seed = int(opts.seed)
    o.mapper.rotation_averaging.random_seed = int(opts.seed)
    o.mapper.global_positioning.random_seed = int(opts.seed)
    o.mapper.global_positioning.use_gpu = False
    ba = o.mapper.bundle_adjustment
    ba.refine_focal_length = bool(opts.refine_intrinsics)
    ba.refine_extra_params = bool(opts.refine_intrinsics)
    ba.ceres.use_gpu = False
    return o


def run_mapper(ws: Workspace, opts: Any) -> MappedCameras:
    """Map with ``opts.mapper``; the largest model's cameras (see the module docstring)."""
    pycolmap = require("pycolmap", extra="matching")
    n = len(ws.names)
    f0 = np.zeros((n, 2))
    c0 = np.zeros((n, 2))
    for k in range(n):
        f0[k], c0[k] = camera_intrinsics(ws.camera(k))
    out_dir = ws.root / f"sparse_{opts.mapper}"
    out_dir.mkdir(exist_ok=True)
    ws.db.close()
    try:
        if opts.mapper == "incremental":
            models = pycolmap.incremental_mapping(ws.database_path, ws.image_dir, out_dir,
                                                  options=_incremental_options(pycolmap, opts, n))
        else:
            models = pycolmap.global_mapping(ws.database_path, ws.image_dir, out_dir,
                                             options=_global_options(pycolmap, opts, n))
    except Exception as exc:  # a failed mapper must not crash the pipeline
        log.warning("pycolmap %s mapping failed: %s", opts.mapper, exc)
        models = {}
    finally:
        ws.db = pycolmap.Database.open(ws.database_path)
    best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)
    res = MappedCameras.empty(n, f0, c0)
    res.num_models = len(models)
    if best is None or best.num_reg_images() == 0:
        return res
    res.num_points3D = int(best.num_points3D())
    index = {name: k for k, name in enumerate(ws.names)}
    for image in best.images.values():
        k = index.get(image.name)
        if k is None or not image.has_pose:
            continue
        pose = image.cam_from_world()
        res.R[k] = np.asarray(pose.rotation.matrix(), dtype=np.float64)
        res.t[k] = np.asarray(pose.translation, dtype=np.float64)
        res.focal_px[k], res.principal_px[k] = camera_intrinsics(best.cameras[image.camera_id])
        res.registered[k] = True
        errs = []
        for p2 in image.points2D:
            if p2.has_point3D():
                uv = image.project_point(best.points3D[p2.point3D_id].xyz)
                if uv is not None:
                    errs.append(float(np.linalg.norm(np.asarray(uv).reshape(2) - p2.xy)))
        res.num_points[k] = len(errs)
        res.reproj_error_px[k] = float(np.mean(errs)) if errs else np.nan
    return res
