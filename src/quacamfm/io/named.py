"""``NamedCameras``: a batch of cameras plus the image name of each, the unit of every file format.

Poses inside are the project's convention (``quacamfm.geometry.cameras``): ``cam_from_world`` in
OpenCV axes, column vectors; quaternions, where used, are XYZW (scalar last).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import roma
import torch

from quacamfm.geometry.cameras import Cameras

__all__ = ["NamedCameras", "validate_named", "validated", "cameras_from_arrays", "plain_info"]


@dataclass
class NamedCameras:
    """``names`` (N image names) and ``cameras`` (a ``Cameras`` batch of shape ``(N,)``).

    Attributes:
        names: image names, unique, in the order of ``cameras``.
        cameras: ``Cameras`` with ``R_cam_from_world (N, 3, 3)``, ``t_cam_from_world (N, 3)``,
            ``focal_px (N, 2)``, ``principal_px (N, 2)``, ``image_hw (N, 2)``.
        uncertainty_deg: optional ``(N,)`` per-camera rotation uncertainty in degrees (NaN where
            unknown); only the project's JSON format stores it.
        meta: free-form facts read from the file (e.g. the RealEstate10K video URL).
        info: optional per-camera facts, one dict per camera in the order of ``names`` (e.g.
            ``{"provenance": "geometry", "inliers": 412, "reproj_px": 0.8}``), made plain JSON
            by :func:`plain_info`; only the project's JSON format stores it.
    """

    names: list[str]
    cameras: Cameras
    uncertainty_deg: torch.Tensor | None = None
    meta: dict = field(default_factory=dict)
    info: list[dict] | None = None

    def __post_init__(self) -> None:
        self.names = [str(n) for n in self.names]
        if self.cameras.R_cam_from_world.dim() != 3:
            raise ValueError(
                "NamedCameras.cameras must be a batch of shape (N,), got batch shape "
                f"{tuple(self.cameras.batch_shape)}"
            )
        if len(self.names) != len(self.cameras):
            raise ValueError(
                f"NamedCameras has {len(self.names)} names but {len(self.cameras)} cameras"
            )
        seen: set[str] = set()
        for n in self.names:
            if n in seen:
                raise ValueError(f"NamedCameras: image name {n!r} appears more than once")
            seen.add(n)
        if self.uncertainty_deg is not None:
            self.uncertainty_deg = torch.as_tensor(self.uncertainty_deg, dtype=torch.float64)
            if tuple(self.uncertainty_deg.shape) != (len(self.names),):
                raise ValueError(
                    f"NamedCameras.uncertainty_deg has shape {tuple(self.uncertainty_deg.shape)}, "
                    f"expected ({len(self.names)},)"
                )
        if self.info is not None:
            self.info = plain_info(self.info, self.names, "NamedCameras.info")

    def __len__(self) -> int:
        return len(self.names)

    def index_of(self, name: str) -> int:
        """Index of image ``name``; ``KeyError`` naming it if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"image {name!r} is not among the {len(self.names)} cameras") from None

    def subset(self, names: list[str]) -> NamedCameras:
        """The cameras of ``names``, in that order."""
        idx = [self.index_of(n) for n in names]
        unc = None if self.uncertainty_deg is None else self.uncertainty_deg[idx]
        info = None if self.info is None else [dict(self.info[i]) for i in idx]
        return NamedCameras(list(names), self.cameras[torch.tensor(idx, dtype=torch.long)], unc,
                            dict(self.meta), info)


def _plain(value, where: str):
    """``value`` as plain JSON (numpy / torch scalars unwrapped, NaN -> None)."""
    if hasattr(value, "tolist") and not isinstance(value, (list, tuple, dict, str)):
        value = value.tolist()  # numpy / torch scalar or array
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        if math.isinf(value):
            raise ValueError(f"{where}: infinite value")
        return None if math.isnan(value) else value
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{k}]") for k, v in enumerate(value)]
    if isinstance(value, dict):
        return {_key(k, where): _plain(v, f"{where}[{k!r}]") for k, v in value.items()}
    raise ValueError(f"{where}: {type(value).__name__} {value!r} is not a JSON value")


def _key(k, where: str) -> str:
    if not isinstance(k, str):
        raise ValueError(f"{where}: key {k!r} is not a string")
    return k


def plain_info(info, names: list[str], source: str | Path) -> list[dict]:
    """Per-camera fact dicts as plain JSON: one dict per name, string keys, values numbers,
    strings, booleans, None (NaN becomes None: unknown), lists or dicts of those. Raises
    ``ValueError`` naming ``source`` and the image at fault."""
    if not isinstance(info, (list, tuple)) or len(info) != len(names):
        got = f"{len(info)} entries" if isinstance(info, (list, tuple)) else type(info).__name__
        raise ValueError(f"{source}: per-camera info must be a list of {len(names)} dicts "
                         f"(one per camera), got {got}")
    out = []
    for name, d in zip(names, info):
        if not isinstance(d, dict):
            raise ValueError(f"{source}: image {name!r}: info must be a dict, got "
                             f"{type(d).__name__} {d!r}")
        out.append(_plain(d, f"{source}: image {name!r}: info"))
    return out


def cameras_from_arrays(R, t, focal, principal, image_hw) -> Cameras:
    """Float64 ``Cameras`` from array-likes ``(N,3,3), (N,3), (N,2), (N,2), (N,2)``."""
    def f64(x):
        return torch.as_tensor(x, dtype=torch.float64).clone()

    return Cameras(f64(R), f64(t), f64(focal), f64(principal), f64(image_hw))


def validate_named(named: NamedCameras, source: str | Path, tol: float = 1e-4) -> None:
    """Raise ``ValueError`` naming ``source`` and the image whose pose or intrinsics are bad.

    Bad means: any value NaN/infinite, a rotation with ``max |R^T R - I| > tol`` or
    ``|det R - 1| > 10 tol``, a non-positive focal length or image size.
    """
    cams = named.cameras
    R = cams.R_cam_from_world.to(torch.float64)
    n = len(named)
    for i in range(n):
        name = named.names[i]
        for attr in ("R_cam_from_world", "t_cam_from_world", "focal_px", "principal_px",
                     "image_hw"):
            v = getattr(cams, attr)[i]
            if not torch.isfinite(v).all():
                raise ValueError(f"{source}: image {name!r}: {attr} contains NaN or infinite "
                                 f"values: {v.tolist()}")
        Ri = R[i]
        orth = (Ri.T @ Ri - torch.eye(3, dtype=torch.float64)).abs().max().item()
        det = torch.linalg.det(Ri).item()
        if orth > tol or abs(det - 1.0) > 10 * tol:
            raise ValueError(
                f"{source}: image {name!r}: R_cam_from_world is not a rotation "
                f"(max |R^T R - I| = {orth:.3g}, det = {det:.6g})"
            )
        if (cams.focal_px[i] <= 0).any():
            raise ValueError(f"{source}: image {name!r}: focal length must be positive, got "
                             f"{cams.focal_px[i].tolist()}")
        if (cams.image_hw[i] <= 0).any():
            raise ValueError(f"{source}: image {name!r}: image size (H, W) must be positive, got "
                             f"{cams.image_hw[i].tolist()}")


def validated(named: NamedCameras, source: str | Path, tol: float = 1e-4) -> NamedCameras:
    """``validate_named`` then return ``named`` with every rotation replaced by the nearest
    rotation (SVD projection onto SO(3)), so that files written with few digits (or float32)
    give exactly orthonormal rotations and exact round trips afterwards."""
    validate_named(named, source, tol)
    c = named.cameras
    R = roma.special_procrustes(c.R_cam_from_world.to(torch.float64))
    cams = Cameras(R, c.t_cam_from_world, c.focal_px, c.principal_px, c.image_hw)
    return NamedCameras(list(named.names), cams, named.uncertainty_deg, dict(named.meta),
                        named.info)
