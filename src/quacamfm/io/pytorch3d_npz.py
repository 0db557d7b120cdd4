"""PyTorch3D-convention ``gt_cameras.npz`` (PoseDiffusion / CO3D style) <-> ``NamedCameras``.

Keys: ``gtR (N, 3, 3)``, ``gtT (N, 3)`` in the PyTorch3D row-vector convention
(``X_cam = X_world R + T``, camera axes +X left, +Y up, +Z forward) and ``gtFL (N, 2)`` focal
lengths in isotropic NDC (``f_px = f_ndc * min(H, W) / 2``). Optional keys written by this
module and read when present: ``gtPP (N, 2)`` principal point in NDC (default 0, the image
centre), ``names (N,)`` and ``image_hw (N, 2)``.

Image names, when the file has no ``names``: the files of a sibling ``images/`` folder, sorted,
if there are exactly N; else ``frame_{i}``. Image size, in this order: the ``image_hw`` argument,
the ``image_hw`` key, the images on disk, else a square ``ASSUMED_SIZE`` image (with a warning).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from quacamfm.geometry.cameras import Cameras
from quacamfm.utils import atomic_path

from ._text import require_file
from .images import read_image_hw
from .named import NamedCameras, validate_named, validated

__all__ = ["read_pytorch3d_npz", "write_pytorch3d_npz", "load_npz_arrays", "ASSUMED_SIZE"]

#: side (pixels) of the square image assumed when nothing tells the image size
ASSUMED_SIZE = 224
_IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff"}


def _sibling_images(path: Path) -> list[Path]:
    folder = path.parent / "images"
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)


def load_npz_arrays(path: str | Path, required: tuple[str, ...] = (),
                    optional: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """The ``required`` and (when present) ``optional`` arrays of an ``.npz`` file, read
    without unpickling anything. A file that is not a readable npz, a missing required array
    or an array stored as Python objects raises ``ValueError`` naming the file and array."""
    import zipfile

    path = require_file(path)
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile):
        raise ValueError(f"{path}: not a readable .npz file (corrupt, truncated or another "
                         "format)") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: a single .npy array, not an .npz archive of named arrays")
    out: dict[str, np.ndarray] = {}
    with data:
        missing = [k for k in required if k not in data.files]
        if missing:
            raise ValueError(f"{path}: missing array(s) {missing} (has {sorted(data.files)})")
        for k in (*required, *optional):
            if k not in data.files:
                continue
            try:
                out[k] = data[k]
            except ValueError:
                raise ValueError(f"{path}: array {k!r} is stored as Python objects, which are "
                                 "not read (for safety); store numbers, or names as a string "
                                 "array (numpy dtype str)") from None
            except (OSError, EOFError, zipfile.BadZipFile):
                raise ValueError(f"{path}: array {k!r} is corrupt or truncated") from None
    return out


def read_pytorch3d_npz(path: str | Path, image_hw: tuple[float, float] | None = None
                       ) -> NamedCameras:
    """Read ``gt_cameras.npz``; ``image_hw`` = (H, W) of every image overrides the sizes."""
    path = require_file(path)
    data = load_npz_arrays(path, ("gtR", "gtT", "gtFL"), ("gtPP", "names", "image_hw"))
    try:
        R = np.asarray(data["gtR"], dtype=np.float64)
        T = np.asarray(data["gtT"], dtype=np.float64)
        FL = np.asarray(data["gtFL"], dtype=np.float64)
        PP = np.asarray(data["gtPP"], dtype=np.float64) if "gtPP" in data else None
        stored_hw = (np.asarray(data["image_hw"], dtype=np.float64) if "image_hw" in data
                     else None)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: gtR, gtT, gtFL, gtPP and image_hw must hold numbers") from None
    n = R.shape[0] if R.ndim == 3 else -1
    if R.shape != (n, 3, 3) or T.shape != (n, 3) or FL.shape not in ((n, 2), (n,), (n, 1)):
        raise ValueError(f"{path}: expected gtR (N,3,3), gtT (N,3), gtFL (N,2), got "
                         f"{R.shape}, {T.shape}, {FL.shape}")
    FL = np.broadcast_to(FL.reshape(n, -1), (n, 2))
    PP = np.zeros((n, 2)) if PP is None else PP
    stored_names = ([str(s) for s in np.asarray(data["names"]).reshape(-1).tolist()]
                    if "names" in data else None)
    if PP.shape != (n, 2):
        raise ValueError(f"{path}: gtPP must be (N, 2) = ({n}, 2), got {PP.shape}")
    images = _sibling_images(path)
    if stored_names is not None:
        if len(stored_names) != n:
            raise ValueError(f"{path}: 'names' has {len(stored_names)} entries for {n} cameras")
        names = stored_names
    elif len(images) == n:
        names = [p.name for p in images]
    else:
        if images:
            warnings.warn(f"{path}: images/ has {len(images)} images for {n} cameras; naming the "
                          "cameras frame_{i}", stacklevel=2)
        names = [f"frame_{i}" for i in range(n)]
    if image_hw is not None:
        hw = np.broadcast_to(np.asarray(image_hw, dtype=np.float64).reshape(-1, 2), (n, 2))
    elif stored_hw is not None:
        hw = np.broadcast_to(stored_hw.reshape(-1, 2), (n, 2))
    elif images and len(images) == n and names == [p.name for p in images]:
        hw = np.asarray([read_image_hw(p) for p in images], dtype=np.float64)
    else:
        warnings.warn(f"{path}: image size unknown (no image_hw, no images/); assuming square "
                      f"{ASSUMED_SIZE}x{ASSUMED_SIZE} images for the pixel intrinsics",
                      stacklevel=2)
        hw = np.full((n, 2), float(ASSUMED_SIZE))
    for i in range(n):
        for key, arr in (("gtR", R), ("gtT", T), ("gtFL", FL)):
            if not np.isfinite(arr[i]).all():
                raise ValueError(f"{path}: image {names[i]!r}: {key} contains NaN or infinite "
                                 "values")
    cams = Cameras.from_pytorch3d(torch.from_numpy(R.copy()), torch.from_numpy(T.copy()),
                                  torch.from_numpy(FL.copy()), torch.from_numpy(PP.copy()),
                                  torch.from_numpy(np.array(hw)))
    named = NamedCameras(names, cams, meta={"source_format": "npz"})
    return validated(named, path)


def write_pytorch3d_npz(path: str | Path, named: NamedCameras) -> Path:
    """Write ``named`` as ``gt_cameras.npz`` (float64; plus ``gtPP``, ``names``, ``image_hw``)."""
    path = Path(path)
    validate_named(named, path)
    p3d = named.cameras.to(torch.float64).to_pytorch3d()
    arrays = {
        "gtR": p3d["R"].numpy(),
        "gtT": p3d["T"].numpy(),
        "gtFL": p3d["focal_ndc"].numpy(),
        "gtPP": p3d["principal_ndc"].numpy(),
        "names": np.asarray(named.names, dtype=np.str_),
        "image_hw": p3d["image_hw"].numpy(),
    }
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    return path
