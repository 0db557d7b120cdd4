"""``read_cameras`` / ``write_cameras``: pick the camera file format from the path (and content).

Formats (``fmt`` names): ``colmap`` (text model folder, or its parent with ``sparse/0``),
``transforms`` (nerfstudio ``transforms.json``), ``npz`` (PyTorch3D ``gt_cameras.npz``),
``json`` (the project's ``quacamfm-cameras``), ``re10k`` (RealEstate10K ``.txt``),
``co3d`` (``frame_annotations.jgz``, read only).
"""

from __future__ import annotations

from pathlib import Path

from quacamfm.utils import read_json

from .co3d import read_co3d_sequence
from .colmap import find_colmap_model, read_colmap_model, write_colmap_model
from .named import NamedCameras
from .nerfstudio import is_transforms_json, read_transforms_json, write_transforms_json
from .pytorch3d_npz import read_pytorch3d_npz, write_pytorch3d_npz
from .quacamfm_json import is_quacamfm_json, read_quacamfm_json, write_quacamfm_json
from .re10k import read_re10k_cameras, write_re10k_cameras

__all__ = ["read_cameras", "write_cameras", "detect_format", "READ_FORMATS", "WRITE_FORMATS"]

READ_FORMATS = ("colmap", "transforms", "npz", "json", "re10k", "co3d")
WRITE_FORMATS = ("colmap", "transforms", "npz", "json", "re10k")


def detect_format(path: str | Path) -> str:
    """Format name of an existing camera file or folder ``path``; ``ValueError`` if unknown."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"camera file or folder not found: {path}")
    if path.is_dir():
        if find_colmap_model(path) is not None:
            return "colmap"
        if (path / "transforms.json").is_file():
            return "transforms"
        if (path / "gt_cameras.npz").is_file():
            return "npz"
        raise ValueError(f"{path}: folder holds no COLMAP text model (cameras.txt + images.txt, "
                         "also under sparse/0), transforms.json or gt_cameras.npz")
    name = path.name
    if name.endswith(".jgz") or name.endswith(".json.gz"):
        return "co3d"
    if path.suffix == ".npz":
        return "npz"
    if path.suffix == ".json":
        obj = read_json(path, "camera file")
        if is_quacamfm_json(obj):
            return "json"
        if is_transforms_json(obj):
            return "transforms"
        raise ValueError(f"{path}: JSON is neither quacamfm-cameras (\"format\" key) nor "
                         "transforms.json (\"frames\" list)")
    if path.suffix == ".txt":
        if name in ("cameras.txt", "images.txt", "points3D.txt"):
            return "colmap"
        return "re10k"
    raise ValueError(f"{path}: unknown camera file format (known: COLMAP text folder, "
                     "transforms.json, .npz, quacamfm .json, RealEstate10K .txt, "
                     "frame_annotations.jgz)")


def read_cameras(path: str | Path, fmt: str | None = None, *,
                 image_hw: tuple[float, float] | None = None,
                 sequence: str | None = None) -> NamedCameras:
    """Read cameras from any supported format (``fmt`` overrides the detection).

    ``image_hw`` (H, W) is used by the formats without pixel sizes (``npz``, ``re10k``);
    ``sequence`` picks the CO3D sequence.
    """
    path = Path(path)
    try:
        return _read(path, fmt, image_hw, sequence)
    except ValueError as exc:  # e.g. NamedCameras' duplicate names: say which file
        if str(path) in str(exc):
            raise
        raise ValueError(f"{path}: {exc}") from exc


def _read(path: Path, fmt: str | None, image_hw, sequence) -> NamedCameras:
    fmt = fmt or detect_format(path)
    if fmt == "colmap":
        return read_colmap_model(path.parent if path.suffix == ".txt" else path)
    if fmt == "transforms":
        return read_transforms_json(path)
    if fmt == "npz":
        return read_pytorch3d_npz(path / "gt_cameras.npz" if path.is_dir() else path,
                                  image_hw=image_hw)
    if fmt == "json":
        return read_quacamfm_json(path)
    if fmt == "re10k":
        return read_re10k_cameras(path, image_hw=image_hw)
    if fmt == "co3d":
        return read_co3d_sequence(path, sequence=sequence)
    raise ValueError(f"unknown camera format {fmt!r} (known: {', '.join(READ_FORMATS)})")


def _guess_write_format(path: Path) -> str:
    if path.name == "transforms.json":
        return "transforms"
    if path.suffix == ".json":
        return "json"
    if path.suffix == ".npz":
        return "npz"
    if path.suffix == ".txt":
        return "re10k"
    if path.suffix == "" or path.is_dir():
        return "colmap"
    raise ValueError(f"{path}: cannot tell the output format from the name; choose it with "
                     f"--to (the fmt argument in Python): one of {', '.join(WRITE_FORMATS)}")


def write_cameras(path: str | Path, named: NamedCameras, fmt: str | None = None) -> Path:
    """Write ``named`` to ``path`` atomically; returns the file or folder written.

    Without ``fmt``: ``transforms.json`` -> transforms, ``*.json`` -> json, ``*.npz`` -> npz,
    ``*.txt`` -> re10k, a folder or a name without suffix -> COLMAP text model.
    """
    path = Path(path)
    fmt = fmt or _guess_write_format(path)
    if fmt == "colmap":
        return write_colmap_model(path, named)
    if fmt == "transforms":
        return write_transforms_json(path, named)
    if fmt == "npz":
        return write_pytorch3d_npz(path / "gt_cameras.npz" if path.is_dir() else path, named)
    if fmt == "json":
        return write_quacamfm_json(path, named)
    if fmt == "re10k":
        return write_re10k_cameras(path, named)
    raise ValueError(f"unknown output camera format {fmt!r} (known: {', '.join(WRITE_FORMATS)})")
