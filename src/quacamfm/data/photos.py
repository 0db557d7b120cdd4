"""A folder of ordinary photos as one pose sample (inference on your own images).

``PhotoFolder(path)`` holds one item (index 0) with all N photos of the folder, sorted by
file name, in the shared item format of :mod:`quacamfm.data.co3d`, plus ``"original_hw"``
``(N, 2)`` (full-resolution H, W after EXIF orientation), ``"paths"`` (N str) and
``"focal_guessed"`` (bool: True when no ground-truth intrinsics were found).

Reading rules:

* Photos: ``.jpg .jpeg .png`` (also ``.webp .bmp .tif .tiff``), EXIF orientation applied,
  any mode converted to 8-bit RGB (16-bit greyscale scaled by 1/257, alpha dropped, palettes
  expanded). Large photos are decoded reduced (``Image.draft``) and thumbnailed so the longer
  side is at most ``max_side``; intrinsics are rescaled accordingly.
* Files with another extension are skipped with a warning (hidden files and the
  ground-truth files below silently). If ``path`` holds no photo but has an ``images/``
  sub-folder, that sub-folder is used.
* A file with a photo extension that cannot be decoded raises ``ValueError`` naming it: its
  header is checked at construction, the full decode (which catches truncated JPEGs) when the
  item is loaded. Fewer than 2 photos raises ``ValueError``.
* Crop: centre square resized to ``image_size``. Without ground-truth intrinsics the focal
  length is guessed as ``focal_guess * max(H, W)`` with the principal point at the centre.
* Ground truth, looked for in the photo folder and then its parent (first found wins):
  ``gt_cameras.npz`` (PyTorch3D ``gtR (N,3,3)``, ``gtT (N,3)``, NDC ``gtFL (N,2)``, optional
  ``gtPP (N,2)``, matched to the photos in sorted-name order, or by an optional ``names``
  array), ``transforms.json`` or a COLMAP text model (``sparse/0``, ``sparse`` or the folder
  itself), both via :func:`quacamfm.io.read_cameras` and matched by image base name. With
  ground truth the item has the canonical pose keys; without it they are absent.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from quacamfm.geometry.cameras import Cameras
from quacamfm.geometry.canonical import ScaleRule
from quacamfm.io.images import load_rgb, read_image_hw

from .co3d import build_pose_item
from .transforms import (
    center_square_box,
    crop_intrinsics,
    crop_resize,
    pil_to_tensor,
)

__all__ = ["PhotoFolder", "PHOTO_EXTS"]

log = logging.getLogger(__name__)

PHOTO_EXTS = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff")
_GT_FILES = ("gt_cameras.npz", "transforms.json", "cameras.txt", "images.txt", "points3D.txt")


def _list_photos(folder: Path) -> list[Path]:
    photos = []
    for p in sorted(folder.iterdir(), key=lambda q: q.name):
        if not p.is_file() or p.name.startswith("."):
            continue
        if p.suffix.lower() in PHOTO_EXTS:
            photos.append(p)
        elif p.name not in _GT_FILES:
            warnings.warn(f"skipping non-image file {p}", stacklevel=3)
    return photos


class PhotoFolder(Dataset):
    """All photos of a folder as a single item (see the module docstring).

    Args:
        path: folder of photos (or a folder with an ``images/`` sub-folder).
        image_size: side S of the square crops.
        max_side: photos are downscaled on load so their longer side is at most this.
        focal_guess: focal length guess in units of the longer image side.
        load_gt: look for ground-truth cameras.
        scale_rule: translation scale rule of the canonical frame (ground truth only).
    """

    def __init__(
        self,
        path: str | Path,
        image_size: int = 224,
        max_side: int = 1024,
        focal_guess: float = 1.2,
        load_gt: bool = True,
        scale_rule: ScaleRule | str = ScaleRule.MEDIAN,
    ) -> None:
        folder = Path(path)
        if not folder.is_dir():
            raise FileNotFoundError(f"photo folder not found: {folder}")
        photos = _list_photos(folder)
        if not photos and (folder / "images").is_dir():
            folder = folder / "images"
            photos = _list_photos(folder)
        if len(photos) < 2:
            raise ValueError(
                f"{folder}: need at least 2 photos ({', '.join(PHOTO_EXTS)}), found {len(photos)}"
            )
        if max_side < image_size:
            raise ValueError(f"max_side ({max_side}) must be >= image_size ({image_size})")
        for p in photos:  # header check: garbage files fail here, naming the file
            read_image_hw(p)
        self.folder = folder
        self.paths = photos
        self.image_size = int(image_size)
        self.max_side = int(max_side)
        self.focal_guess = float(focal_guess)
        self.scale_rule = ScaleRule(scale_rule)
        self.gt_source: Path | None = None
        self._gt: dict[str, Any] | None = None
        if load_gt:
            self._find_gt()

    # ---------------------------------------------------------------- ground truth
    def _find_gt(self) -> None:
        for d in (self.folder, self.folder.parent):
            npz = d / "gt_cameras.npz"
            if npz.is_file():
                self._gt = {"kind": "npz", "path": npz}
                self.gt_source = npz
                return
            tj = d / "transforms.json"
            if tj.is_file():
                self._gt = {"kind": "named", "path": tj}
                self.gt_source = tj
                return
            for cand in (d / "sparse" / "0", d / "sparse", d):
                if (cand / "cameras.txt").is_file() and (cand / "images.txt").is_file():
                    self._gt = {"kind": "named", "path": cand}
                    self.gt_source = cand
                    return

    def _gt_cameras(self, original_hw: torch.Tensor) -> Cameras | None:
        """Ground-truth cameras of the photos, intrinsics in full-resolution pixels."""
        if self._gt is None:
            return None
        src: Path = self._gt["path"]
        n = len(self.paths)
        if self._gt["kind"] == "npz":
            with np.load(src) as d:
                missing = [k for k in ("gtR", "gtT", "gtFL") if k not in d]
                if missing:
                    raise ValueError(f"{src}: missing arrays {missing}")
                R, T, fl = d["gtR"], d["gtT"], d["gtFL"]
                pp = d["gtPP"] if "gtPP" in d else np.zeros((len(R), 2))
                names = [str(s) for s in d["names"]] if "names" in d else None
            if names is not None:
                idx = {Path(s).name: i for i, s in enumerate(names)}
                lost = [p.name for p in self.paths if p.name not in idx]
                if lost:
                    raise ValueError(f"{src}: no cameras for photos {lost[:5]}")
                order = [idx[p.name] for p in self.paths]
            else:
                if len(R) != n:
                    raise ValueError(
                        f"{src}: has {len(R)} cameras but {self.folder} has {n} photos "
                        "(matched in sorted-name order)"
                    )
                order = list(range(n))
            t64 = torch.float64
            return Cameras.from_pytorch3d(
                torch.as_tensor(R[order], dtype=t64), torch.as_tensor(T[order], dtype=t64),
                torch.as_tensor(fl[order], dtype=t64), torch.as_tensor(pp[order], dtype=t64),
                original_hw.to(t64),
            )  # fmt: skip
        from quacamfm.io import read_cameras

        named = read_cameras(src)
        idx = {Path(s).name: i for i, s in enumerate(named.names)}
        lost = [p.name for p in self.paths if p.name not in idx]
        if lost:
            raise ValueError(f"{src}: no cameras for photos {lost[:5]} (of {n})")
        cams = named.cameras[torch.tensor([idx[p.name] for p in self.paths])].to(torch.float64)
        # intrinsics refer to cams.image_hw; express them for the full-resolution photo
        s = original_hw.to(torch.float64).flip(-1) / cams.image_hw.flip(-1)
        return Cameras(cams.R_cam_from_world, cams.t_cam_from_world, cams.focal_px * s,
                       cams.principal_px * s, original_hw.to(torch.float64))

    # ---------------------------------------------------------------------- access
    @property
    def has_ground_truth(self) -> bool:
        return self._gt is not None

    def __len__(self) -> int:
        return 1

    def _frame_key(self, p: Path) -> str:
        return f"photos/{self.folder.name}/{p.stem}"

    def __getitem__(self, index: int) -> dict[str, Any]:
        if int(index) != 0:
            raise IndexError(f"PhotoFolder has a single item (index 0), got {index}")
        imgs, loaded_hw, orig_hw = [], [], []
        for p in self.paths:
            img, ohw = load_rgb(p, self.max_side)
            box = center_square_box(img.height, img.width)
            imgs.append(pil_to_tensor(crop_resize(img, box, self.image_size)))
            loaded_hw.append((img.height, img.width))
            orig_hw.append(ohw)
        lhw = torch.tensor(loaded_hw, dtype=torch.float64)
        ohw = torch.tensor(orig_hw, dtype=torch.float64)
        cams = self._gt_cameras(ohw)
        to_loaded = lhw.flip(-1) / ohw.flip(-1)  # (N, 2) x, y scale
        if cams is not None and cams.focal_px.isfinite().all():
            focal = cams.focal_px * to_loaded
            principal = cams.principal_px * to_loaded
            guessed = False
        else:
            focal = (self.focal_guess * lhw.max(dim=-1).values)[:, None].expand(-1, 2)
            principal = lhw.flip(-1) / 2.0
            guessed = True
        boxes = torch.tensor([center_square_box(h, w) for h, w in loaded_hw], dtype=torch.float64)
        f, pp = crop_intrinsics(focal, principal, boxes, self.image_size)
        keys = [self._frame_key(p) for p in self.paths]
        images = torch.stack(imgs)
        if cams is not None:
            item = build_pose_item(
                cams.R_cam_from_world, cams.t_cam_from_world, f, pp, self.image_size, keys,
                self.folder.name, "photos", images=images, scale_rule=self.scale_rule,
            )  # fmt: skip
        else:
            n = len(self.paths)
            item = {
                "images": images,
                "focal_px": f,
                "principal_px": pp,
                "image_hw": torch.full((n, 2), float(self.image_size)),
                "frame_keys": keys,
                "sequence": self.folder.name,
                "category": "photos",
            }
        item["original_hw"] = ohw.float()
        item["paths"] = [str(p) for p in self.paths]
        item["focal_guessed"] = guessed
        return item

    def iter_frames(self) -> Iterator[tuple[str, torch.Tensor]]:
        """Yield ``(frame_key, image (3, S, S))`` for every photo."""
        for p in self.paths:
            img, _ = load_rgb(p, self.max_side)
            box = center_square_box(img.height, img.width)
            yield self._frame_key(p), pil_to_tensor(crop_resize(img, box, self.image_size))
