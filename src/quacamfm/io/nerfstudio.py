"""nerfstudio / NeRF / instant-ngp ``transforms.json`` <-> ``NamedCameras``.

``frames[i].transform_matrix`` is camera-to-world with **OpenGL** camera axes (+Y up, looking
down -Z): ``c2w_gl = c2w_cv @ diag(1, -1, -1, 1)``. Intrinsics ``fl_x, fl_y, cx, cy, w, h`` are
global or per frame (per frame wins); ``camera_angle_x`` (original NeRF) is accepted when
``fl_x`` is missing. Distortion keys (``k1 k2 k3 k4 p1 p2``) are ignored with a warning.
Image name = basename of ``file_path`` (``./images/r_0`` without extension -> the matching file
on disk if there is one, else ``r_0``).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path, PurePosixPath

import roma
import torch

from quacamfm.geometry.cameras import Cameras
from quacamfm.utils import atomic_write_json, read_json

from .images import read_image_hw
from .named import NamedCameras, validate_named, validated

__all__ = ["read_transforms_json", "write_transforms_json", "is_transforms_json",
           "name_from_file_path"]

_DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
_IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".JPG", ".JPEG", ".PNG", ".webp", ".exr")


def is_transforms_json(obj) -> bool:
    """True if the decoded JSON ``obj`` looks like a ``transforms.json`` (has ``frames``)."""
    return isinstance(obj, dict) and isinstance(obj.get("frames"), list)


def _resolve_image(root: Path, file_path: str) -> Path | None:
    """The image file ``file_path`` refers to under ``root`` (trying extensions), or None."""
    p = root / file_path.replace("\\", "/")
    if p.is_file():
        return p
    if not p.suffix:
        for ext in _IMAGE_EXTS:
            q = p.with_name(p.name + ext)
            if q.is_file():
                return q
    return None


def name_from_file_path(file_path: str, root: Path | None = None) -> str:
    """Image name for a ``file_path``: its basename; with no extension, the existing file's name
    under ``root`` if one matches, else the bare basename."""
    base = PurePosixPath(file_path.replace("\\", "/")).name
    if root is not None and not PurePosixPath(base).suffix:
        found = _resolve_image(root, file_path)
        if found is not None:
            return found.name
    return base


def _image_size(root: Path, file_path: str) -> tuple[float, float] | None:
    found = _resolve_image(root, file_path)
    if found is None:
        return None
    h, w = read_image_hw(found)
    return float(h), float(w)


def read_transforms_json(path: str | Path) -> NamedCameras:
    """Read a ``transforms.json`` file (or a folder holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "transforms.json"
    data = read_json(path, "camera file")
    if not is_transforms_json(data):
        raise ValueError(f"{path}: not a transforms.json (no 'frames' list)")
    if not data["frames"]:
        raise ValueError(f"{path}: 'frames' is empty")
    root = path.parent
    names, c2ws, focal, principal, hws = [], [], [], [], []
    distorted = False
    for i, fr in enumerate(data["frames"]):
        where = f"{path}: frames[{i}]"
        if not isinstance(fr, dict) or "file_path" not in fr or "transform_matrix" not in fr:
            raise ValueError(f"{where}: needs 'file_path' and 'transform_matrix'")
        fp = str(fr["file_path"])
        where = f"{path}: frames[{i}] ({fp!r})"
        def get(key, fr=fr):
            return fr.get(key, data.get(key))

        try:
            M = torch.tensor(fr["transform_matrix"], dtype=torch.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: transform_matrix is not a numeric matrix") from None
        if tuple(M.shape) not in ((4, 4), (3, 4)):
            raise ValueError(f"{where}: transform_matrix must be 4x4 or 3x4, got {tuple(M.shape)}")
        w, h = get("w"), get("h")
        if w is None or h is None:
            hw = _image_size(root, fp)
            if hw is None:
                raise ValueError(f"{where}: no 'w'/'h' and the image is not on disk to measure")
            h, w = hw
        w, h = float(w), float(h)
        fx, fy = get("fl_x"), get("fl_y")
        if fx is None and get("camera_angle_x") is not None:
            fx = 0.5 * w / math.tan(0.5 * float(get("camera_angle_x")))
        if fy is None and get("fl_x") is None and get("camera_angle_y") is not None:
            fy = 0.5 * h / math.tan(0.5 * float(get("camera_angle_y")))
        if fx is None and fy is None:
            raise ValueError(f"{where}: no focal length (fl_x/fl_y/camera_angle_x)")
        fx = float(fy if fx is None else fx)
        fy = float(fx if fy is None else fy)
        cx = float(get("cx")) if get("cx") is not None else w / 2.0
        cy = float(get("cy")) if get("cy") is not None else h / 2.0
        if any(float(get(k) or 0.0) != 0.0 for k in _DISTORTION_KEYS):
            distorted = True
        names.append(name_from_file_path(fp, root))
        c2ws.append(M[:3, :4])
        focal.append((fx, fy))
        principal.append((cx, cy))
        hws.append((h, w))
    if distorted:
        warnings.warn(f"{path}: distortion coefficients are ignored (pinhole only)", stacklevel=2)
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ValueError(f"{path}: several frames share the image name(s) {sorted(dup)[:3]}")
    c2w = torch.stack(c2ws)
    if not torch.isfinite(c2w).all():
        bad = int((~torch.isfinite(c2w)).flatten(1).any(1).nonzero()[0])
        raise ValueError(f"{path}: image {names[bad]!r}: transform_matrix has NaN/inf")
    f64 = torch.float64
    cams = Cameras.from_opengl_c2w(c2w, torch.tensor(focal, dtype=f64),
                                   torch.tensor(principal, dtype=f64), torch.tensor(hws, dtype=f64))
    validate_named(NamedCameras(names, cams), path)
    # project the camera-to-world rotation onto SO(3) *before* deriving t = -R C, so that the
    # pose stays exactly consistent with the centres in the file
    c2w = c2w.clone()
    c2w[:, :3, :3] = roma.special_procrustes(c2w[:, :3, :3])
    cams = Cameras.from_opengl_c2w(c2w, cams.focal_px, cams.principal_px, cams.image_hw)
    named = NamedCameras(names, cams, meta={"source_format": "transforms"})
    return validated(named, path)


def _num(x: float):
    return int(x) if float(x).is_integer() else float(x)


def write_transforms_json(path: str | Path, named: NamedCameras, image_dir: str = "images") -> Path:
    """Write ``named`` as ``transforms.json`` (atomically); ``path`` may be a folder.

    ``file_path`` is ``<image_dir>/<name>``; intrinsics are global if shared by all cameras,
    else per frame; ``camera_model`` is ``PINHOLE``.
    """
    path = Path(path)
    if path.is_dir() or path.suffix != ".json":
        path = path / "transforms.json"
    validate_named(named, path)
    cams = named.cameras.to(torch.float64)
    c2w = cams.to_opengl_c2w()
    intr = torch.cat([cams.focal_px, cams.principal_px, cams.image_hw.flip(-1)], dim=-1)
    shared = bool((intr == intr[:1]).all())
    keys = ("fl_x", "fl_y", "cx", "cy", "w", "h")

    def intr_dict(row):
        d = {k: float(v) for k, v in zip(keys[:4], row[:4].tolist())}
        d["w"], d["h"] = _num(row[4].item()), _num(row[5].item())
        return d

    out: dict = {"camera_model": "PINHOLE"}
    if shared:
        out.update(intr_dict(intr[0]))
    frames = []
    for i, name in enumerate(named.names):
        fr = {"file_path": f"{image_dir}/{name}" if image_dir else name,
              "transform_matrix": c2w[i].tolist()}
        if not shared:
            fr.update(intr_dict(intr[i]))
        frames.append(fr)
    out["frames"] = frames
    atomic_write_json(path, out)
    return path
