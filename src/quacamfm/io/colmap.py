"""COLMAP text models (``cameras.txt``, ``images.txt``, ``points3D.txt``) <-> ``NamedCameras``.

COLMAP stores world-to-camera poses in OpenCV axes like the project, but its quaternions are
**WXYZ** (``QW QX QY QZ``); they are converted to/from the project's XYZW only here.
Only the pinhole part of a camera model is kept (focal length and principal point); distortion
parameters are dropped with a warning.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import torch

from quacamfm.geometry.quaternion import quat_to_rotmat, rotmat_to_quat, wxyz_to_xyzw, xyzw_to_wxyz
from quacamfm.utils import atomic_dir

from ._text import fmt_float, parse_floats, require_file
from .named import NamedCameras, cameras_from_arrays, validate_named, validated

__all__ = ["read_colmap_model", "write_colmap_model", "find_colmap_model", "COLMAP_MODELS"]

#: largest accepted ``| |q| - 1 |`` of a quaternion in ``images.txt`` (COLMAP writes unit ones)
QUAT_NORM_TOL = 1e-3

#: model name -> (number of parameters, number of leading pinhole parameters:
#: 3 -> ``f cx cy``, 4 -> ``fx fy cx cy``); the remaining parameters are distortion.
COLMAP_MODELS: dict[str, tuple[int, int]] = {
    "SIMPLE_PINHOLE": (3, 3),
    "PINHOLE": (4, 4),
    "SIMPLE_RADIAL": (4, 3),
    "RADIAL": (5, 3),
    "OPENCV": (8, 4),
    "FULL_OPENCV": (12, 4),
}


_MODEL_FILES = {"cameras.txt", "images.txt", "points3D.txt", "rigs.txt", "frames.txt"}


def find_colmap_model(path: str | Path) -> Path | None:
    """The folder holding ``cameras.txt`` + ``images.txt`` at ``path``, ``path/sparse/0`` or
    ``path/sparse``; ``None`` if there is none."""
    path = Path(path)
    for cand in (path, path / "sparse" / "0", path / "sparse"):
        if (cand / "cameras.txt").is_file() and (cand / "images.txt").is_file():
            return cand
    return None


def _data_lines(path: Path):
    """Yield ``(lineno, stripped line)`` of every line of ``path`` (1-based numbers)."""
    with open(path, encoding="utf-8") as fh:
        for i, line in enumerate(fh, start=1):
            yield i, line.strip()


def _read_cameras_txt(path: Path) -> dict[int, tuple[float, float, float, float, int, int]]:
    cams: dict[int, tuple[float, float, float, float, int, int]] = {}
    dropped: list[str] = []
    for lineno, line in _data_lines(path):
        if not line or line.startswith("#"):
            continue
        el = line.split()
        if len(el) < 4:
            raise ValueError(f"{path}:{lineno}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...',"
                             f" got {line!r}")
        model = el[1]
        if model not in COLMAP_MODELS:
            raise ValueError(f"{path}:{lineno}: unsupported camera model {model!r} "
                             f"(supported: {', '.join(COLMAP_MODELS)})")
        n_params, n_pin = COLMAP_MODELS[model]
        try:
            cam_id, width, height = int(el[0]), int(el[2]), int(el[3])
        except ValueError:
            raise ValueError(f"{path}:{lineno}: CAMERA_ID, WIDTH, HEIGHT must be integers, got "
                             f"{line!r}") from None
        params = parse_floats(el[4:], path, lineno, f"{model} parameters")
        if len(params) != n_params:
            raise ValueError(f"{path}:{lineno}: camera model {model} needs {n_params} parameters,"
                             f" got {len(params)}")
        if cam_id in cams:
            raise ValueError(f"{path}:{lineno}: CAMERA_ID {cam_id} appears twice")
        if n_pin == 3:
            f, cx, cy = params[:3]
            fx = fy = f
        else:
            fx, fy, cx, cy = params[:4]
        if any(p != 0.0 for p in params[n_pin:]):
            dropped.append(f"{cam_id} ({model})")
        cams[cam_id] = (fx, fy, cx, cy, height, width)
    if dropped:
        warnings.warn(f"{path}: distortion parameters of camera(s) {', '.join(dropped[:5])}"
                      f"{' ...' if len(dropped) > 5 else ''} are ignored (pinhole only)",
                      stacklevel=3)
    return cams


def read_colmap_model(path: str | Path) -> NamedCameras:
    """Read a COLMAP text model folder (or its parent with ``sparse/0``).

    Returns ``NamedCameras`` in the order of ``images.txt``; ``QW QX QY QZ`` (WXYZ) must be a
    unit quaternion (``| |q| - 1 | <= QUAT_NORM_TOL``; rounding only is normalised away) and is
    turned into ``R_cam_from_world``. An IMAGE_ID or NAME that appears twice is refused, naming
    the file and both lines.
    """
    path = Path(path)
    model = find_colmap_model(path)
    if model is None:
        if not path.exists():
            raise FileNotFoundError(f"COLMAP model folder not found: {path}")
        raise FileNotFoundError(f"no cameras.txt + images.txt in {path} (nor in sparse/0)")
    cams_path = require_file(model / "cameras.txt")
    imgs_path = require_file(model / "images.txt")
    cams = _read_cameras_txt(cams_path)

    names: list[str] = []
    quats: list[list[float]] = []
    trans: list[list[float]] = []
    intr: list[tuple] = []
    lines = list(_data_lines(imgs_path))
    ids: dict[int, int] = {}
    name_line: dict[str, int] = {}
    k = 0
    while k < len(lines):
        lineno, line = lines[k]
        k += 1
        if not line or line.startswith("#"):
            continue
        el = line.split()
        if len(el) < 10:
            raise ValueError(f"{imgs_path}:{lineno}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ "
                             f"CAMERA_ID NAME', got {line!r}")
        vals = parse_floats(el[1:8], imgs_path, lineno, "QW QX QY QZ TX TY TZ")
        try:
            cam_id = int(el[8])
        except ValueError:
            raise ValueError(f"{imgs_path}:{lineno}: CAMERA_ID must be an integer, got "
                             f"{el[8]!r}") from None
        if cam_id not in cams:
            raise ValueError(f"{imgs_path}:{lineno}: CAMERA_ID {cam_id} is not in {cams_path}")
        name = " ".join(el[9:])
        try:
            image_id = int(el[0])
        except ValueError:
            raise ValueError(f"{imgs_path}:{lineno}: IMAGE_ID must be an integer, got "
                             f"{el[0]!r}") from None
        if image_id in ids:
            raise ValueError(f"{imgs_path}:{lineno}: IMAGE_ID {image_id} appears twice (also "
                             f"on line {ids[image_id]})")
        if name in name_line:
            raise ValueError(f"{imgs_path}:{lineno}: image NAME {name!r} appears twice (also on "
                             f"line {name_line[name]})")
        ids[image_id], name_line[name] = lineno, lineno
        q = torch.tensor(vals[:4], dtype=torch.float64)
        qn = q.norm().item()
        if not torch.isfinite(q).all() or not abs(qn - 1.0) <= QUAT_NORM_TOL:
            raise ValueError(f"{imgs_path}:{lineno}: IMAGE_ID {image_id} ({name!r}): "
                             f"QW QX QY QZ = {vals[:4]} is not a unit quaternion (norm "
                             f"{qn:.6g}; COLMAP writes unit quaternions)")
        quats.append((q / qn).tolist())
        trans.append(vals[4:7])
        intr.append(cams[cam_id])
        names.append(name)
        k += 1  # the POINTS2D line that follows every image line (may be empty)
    if not names:
        raise ValueError(f"{imgs_path}: no images")
    q_wxyz = torch.tensor(quats, dtype=torch.float64)
    R = quat_to_rotmat(wxyz_to_xyzw(q_wxyz))
    it = torch.tensor(intr, dtype=torch.float64)
    named = NamedCameras(names, cameras_from_arrays(R, trans, it[:, 0:2], it[:, 2:4], it[:, 4:6]),
                         meta={"source_format": "colmap"})
    return validated(named, imgs_path)


def write_colmap_model(path: str | Path, named: NamedCameras) -> Path:
    """Write ``named`` as a COLMAP text model folder ``path`` (atomically: temp dir, rename).

    ``cameras.txt`` holds PINHOLE cameras, one per distinct (size, intrinsics); ``images.txt``
    ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (WXYZ, ``QW >= 0``) then an empty line;
    ``points3D.txt`` is empty. Image sizes are rounded to integers (COLMAP needs integers).
    """
    path = Path(path)
    validate_named(named, path)
    if path.exists():
        if not path.is_dir():
            raise ValueError(f"{path} exists and is not a folder; cannot write a COLMAP model")
        other = sorted(p.name for p in path.iterdir() if p.name not in _MODEL_FILES)
        if other:
            raise ValueError(f"{path} already holds other files ({', '.join(other[:3])}...); "
                             "refusing to replace it with a COLMAP model, pick an empty folder")
    for n in named.names:
        if not n or any(c.isspace() for c in n):
            raise ValueError(f"{path}: COLMAP image names cannot be empty or contain whitespace: "
                             f"{n!r}")
    cams = named.cameras
    hw = cams.image_hw.to(torch.float64)
    if (hw - hw.round()).abs().max() > 1e-6:
        warnings.warn(f"{path}: image sizes are not integers; COLMAP needs integers, rounding",
                      stacklevel=2)
    cam_keys: dict[tuple, int] = {}
    cam_lines: list[str] = []
    img_cam: list[int] = []
    for i in range(len(named)):
        h, w = (int(round(v)) for v in hw[i].tolist())
        fx, fy = cams.focal_px[i].tolist()
        cx, cy = cams.principal_px[i].tolist()
        key = (w, h, fx, fy, cx, cy)
        if key not in cam_keys:
            cam_keys[key] = len(cam_keys) + 1
            cam_lines.append(f"{cam_keys[key]} PINHOLE {w} {h} " + " ".join(
                fmt_float(v) for v in (fx, fy, cx, cy)))
        img_cam.append(cam_keys[key])
    q = xyzw_to_wxyz(rotmat_to_quat(cams.R_cam_from_world.to(torch.float64), check=False))
    q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)
    t = cams.t_cam_from_world.to(torch.float64)
    img_lines = []
    for i, name in enumerate(named.names):
        nums = " ".join(fmt_float(v) for v in (*q[i].tolist(), *t[i].tolist()))
        img_lines.append(f"{i + 1} {nums} {img_cam[i]} {name}")
        img_lines.append("")
    cameras_txt = ("# Camera list with one line of data per camera:\n"
                   "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n"
                   f"# Number of cameras: {len(cam_lines)}\n" + "\n".join(cam_lines) + "\n")
    images_txt = ("# Image list with two lines of data per image:\n"
                  "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n"
                  "#   POINTS2D[] as (X, Y, POINT3D_ID)\n"
                  f"# Number of images: {len(named)}, mean observations per image: 0\n"
                  + "\n".join(img_lines) + "\n")
    points_txt = ("# 3D point list with one line of data per point:\n"
                  "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
                  "# Number of points: 0, mean track length: 0\n")
    with atomic_dir(path) as tmp:
        (tmp / "cameras.txt").write_text(cameras_txt, encoding="utf-8")
        (tmp / "images.txt").write_text(images_txt, encoding="utf-8")
        (tmp / "points3D.txt").write_text(points_txt, encoding="utf-8")
    return path
