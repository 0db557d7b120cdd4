"""The project's own camera JSON (format ``quacamfm-cameras``, version 1) <-> ``NamedCameras``.

Layout::

    {"format": "quacamfm-cameras", "version": 1,
     "conventions": {...words and keys stating the conventions...},
     "cameras": [{"name", "R_cam_from_world" (3x3), "t_cam_from_world" (3),
                  "q_cam_from_world_xyzw" (4, XYZW, scalar last), "focal_px" (fx, fy),
                  "principal_px" (cx, cy), "image_hw" (H, W), optional "uncertainty_deg",
                  optional "info" (the camera's facts, e.g. {"provenance": "geometry",
                  "inliers": 412, "reproj_px": 0.8}; see ``NamedCameras.info``)}]}

``R_cam_from_world`` is the reference when present; the quaternion must agree with it.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch

from quacamfm.geometry.quaternion import quat_to_rotmat, rotmat_geodesic, rotmat_to_quat
from quacamfm.utils import atomic_write_json, read_json

from .named import NamedCameras, cameras_from_arrays, validate_named, validated

__all__ = ["read_quacamfm_json", "write_quacamfm_json", "is_quacamfm_json", "FORMAT_NAME",
           "FORMAT_VERSION", "CONVENTIONS"]

FORMAT_NAME = "quacamfm-cameras"
FORMAT_VERSION = 1
CONVENTIONS = {
    "pose": "cam_from_world",
    "equation": "x_cam = R_cam_from_world @ x_world + t_cam_from_world (column vectors)",
    "camera_axes": "OpenCV: +X right, +Y down, +Z forward",
    "quaternion_order": "XYZW (scalar last)",
    "intrinsics": "pixels: u = fx * X / Z + cx, v = fy * Y / Z + cy",
    "units": "pixels for focal_px, principal_px, image_hw; degrees for uncertainty_deg",
    "image_hw": "(H, W)",
}
_Q_TOL_RAD = 1e-5


def is_quacamfm_json(obj) -> bool:
    """True if the decoded JSON ``obj`` is in the project's camera format."""
    return isinstance(obj, dict) and obj.get("format") == FORMAT_NAME


def _vec(cam: dict, key: str, shape: tuple, where: str) -> torch.Tensor:
    try:
        v = torch.tensor(cam[key], dtype=torch.float64)
    except KeyError:
        raise ValueError(f"{where}: missing {key!r}") from None
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {key!r} is not numeric") from None
    if tuple(v.shape) != shape:
        raise ValueError(f"{where}: {key!r} must have shape {shape}, got {tuple(v.shape)}")
    if not torch.isfinite(v).all():
        raise ValueError(f"{where}: {key!r} contains NaN or infinite values")
    return v


def read_quacamfm_json(path: str | Path) -> NamedCameras:
    """Read a ``quacamfm-cameras`` v1 JSON file."""
    path = Path(path)
    data = read_json(path, "camera file")
    if not is_quacamfm_json(data):
        raise ValueError(f"{path}: not a {FORMAT_NAME} file (no \"format\": \"{FORMAT_NAME}\")")
    if data.get("version") != FORMAT_VERSION:
        raise ValueError(f"{path}: unsupported {FORMAT_NAME} version {data.get('version')!r} "
                         f"(this reader knows version {FORMAT_VERSION})")
    conv = data.get("conventions", {})
    if conv.get("pose", "cam_from_world") != "cam_from_world" or \
            not str(conv.get("quaternion_order", "XYZW")).startswith("XYZW"):
        raise ValueError(f"{path}: conventions {conv} differ from cam_from_world / XYZW")
    entries = data.get("cameras")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: 'cameras' must be a non-empty list")
    names, Rs, ts, fs, ps, hws, unc, info = [], [], [], [], [], [], [], []
    for i, cam in enumerate(entries):
        if not isinstance(cam, dict) or "name" not in cam:
            raise ValueError(f"{path}: cameras[{i}] must be an object with a 'name'")
        where = f"{path}: image {cam['name']!r} (cameras[{i}])"
        R = None
        if "R_cam_from_world" in cam:
            R = _vec(cam, "R_cam_from_world", (3, 3), where)
        if "q_cam_from_world_xyzw" in cam:
            q = _vec(cam, "q_cam_from_world_xyzw", (4,), where)
            if abs(q.norm().item() - 1.0) > 1e-6:
                raise ValueError(f"{where}: q_cam_from_world_xyzw is not a unit quaternion "
                                 f"(norm {q.norm().item():.6g})")
            Rq = quat_to_rotmat(q)
            if R is None:
                R = Rq
            elif rotmat_geodesic(R, Rq).item() > _Q_TOL_RAD:
                raise ValueError(f"{where}: q_cam_from_world_xyzw disagrees with "
                                 f"R_cam_from_world by {math.degrees(rotmat_geodesic(R, Rq)):.3g}"
                                 " deg (is the quaternion WXYZ instead of XYZW?)")
        if R is None:
            raise ValueError(f"{where}: needs R_cam_from_world or q_cam_from_world_xyzw")
        names.append(str(cam["name"]))
        Rs.append(R)
        ts.append(_vec(cam, "t_cam_from_world", (3,), where))
        fs.append(_vec(cam, "focal_px", (2,), where))
        ps.append(_vec(cam, "principal_px", (2,), where))
        hws.append(_vec(cam, "image_hw", (2,), where))
        u = cam.get("uncertainty_deg")
        unc.append(float("nan") if u is None else float(u))
        if "info" in cam and not isinstance(cam["info"], dict):
            raise ValueError(f"{where}: 'info' must be an object, got {cam['info']!r}")
        info.append(cam.get("info", {}))
    has_unc = any(not math.isnan(u) for u in unc)
    named = NamedCameras(
        names,
        cameras_from_arrays(torch.stack(Rs), torch.stack(ts), torch.stack(fs), torch.stack(ps),
                            torch.stack(hws)),
        uncertainty_deg=torch.tensor(unc, dtype=torch.float64) if has_unc else None,
        meta={"source_format": "json"},
        info=info if any("info" in cam for cam in entries) else None,
    )
    return validated(named, path)


def write_quacamfm_json(path: str | Path, named: NamedCameras,
                        facts: dict | None = None) -> Path:
    """Write ``named`` as ``quacamfm-cameras`` v1 JSON (atomically); ``facts`` are extra
    top-level entries (e.g. ``{"prediction": {...}}``, how the cameras were made)."""
    path = Path(path)
    validate_named(named, path)
    cams = named.cameras.to(torch.float64)
    q = rotmat_to_quat(cams.R_cam_from_world, check=False)
    out = []
    for i, name in enumerate(named.names):
        entry = {
            "name": name,
            "R_cam_from_world": cams.R_cam_from_world[i].tolist(),
            "t_cam_from_world": cams.t_cam_from_world[i].tolist(),
            "q_cam_from_world_xyzw": q[i].tolist(),
            "focal_px": cams.focal_px[i].tolist(),
            "principal_px": cams.principal_px[i].tolist(),
            "image_hw": cams.image_hw[i].tolist(),
        }
        if named.uncertainty_deg is not None and not math.isnan(named.uncertainty_deg[i]):
            entry["uncertainty_deg"] = float(named.uncertainty_deg[i])
        if named.info is not None:
            entry["info"] = named.info[i]
        out.append(entry)
    atomic_write_json(path, {"format": FORMAT_NAME, "version": FORMAT_VERSION,
                             "conventions": CONVENTIONS, **(facts or {}), "cameras": out})
    return path
