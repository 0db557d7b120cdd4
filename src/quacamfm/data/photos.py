"""A folder of ordinary photos as one pose sample (inference on your own images).

``PhotoFolder(path)`` holds one item (index 0) with all N photos of the folder, sorted by
file name, in the shared item format of :mod:`quacamfm.data.co3d`, plus ``"original_hw"``
``(N, 2)`` (full-resolution H, W after EXIF orientation), ``"paths"`` (N str),
``"crop_box_px"`` ``(N, 4)`` float64 (the square crop ``(x0, y0, x1, y1)`` in full-resolution
pixels: crop pixel = ``(x - x0) * S / (x1 - x0)``, the map its intrinsics went through) and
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
  item is loaded. Fewer than 2 photos raises ``ValueError``; so does a photo whose shorter side
  is below ``MIN_PHOTO_SIDE`` pixels (no usable content), or one above Pillow's
  decompression-bomb limit (naming the file and its size). Byte-identical photos are accepted
  with a warning naming both files (they are the same view: their predicted poses differ only
  by the model's error). ``path`` must be a folder (a photo file is refused, saying so).
* Crop: centre square resized to ``image_size``. Without ground-truth intrinsics the focal
  length is guessed as ``focal_guess * max(H, W)`` with the principal point at the centre.
* Ground truth, looked for in the photo folder and then its parent (first found wins):
  ``gt_cameras.npz`` (PyTorch3D ``gtR (N,3,3)``, ``gtT (N,3)``, NDC ``gtFL (N,2)``, optional
  ``gtPP (N,2)``, matched to the photos in sorted-name order, or by an optional ``names``
  array), ``transforms.json`` or a COLMAP text model (``sparse/0``, ``sparse`` or the folder
  itself), both via :func:`quacamfm.io.read_cameras` and matched by image base name. With
  ground truth the item has the canonical pose keys; without it they are absent.
* Ground truth for only some photos (an extra photo beside ``gt_cameras.npz``, a frame missing
  from ``transforms.json``) raises ``ValueError`` naming the file and the photos, unless
  ``allow_partial_gt`` (``quacamfm predict``): then the item has no pose keys, a warning names
  the photos without cameras, and :attr:`PhotoFolder.partial_ground_truth` holds the cameras
  of the matched photos (predict scores those). With ``allow_partial_gt``, an npz without
  ``names`` whose camera count differs from the photo count cannot be matched and is ignored
  with a warning.
"""

from __future__ import annotations

import hashlib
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
from quacamfm.io.dispatch import read_cameras
from quacamfm.io.images import load_rgb, read_image_hw
from quacamfm.io.named import NamedCameras
from quacamfm.io.pytorch3d_npz import load_npz_arrays

from .co3d import build_pose_item
from .transforms import (
    center_square_box,
    crop_intrinsics,
    crop_resize,
    pil_to_tensor,
)

__all__ = ["PhotoFolder", "PHOTO_EXTS", "MIN_PHOTO_SIDE"]

log = logging.getLogger(__name__)

PHOTO_EXTS = (".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff")
#: smallest accepted shorter side of a photo, in pixels
MIN_PHOTO_SIDE = 8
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
        allow_partial_gt: ground truth for only some photos is a warning, not an error.
        gt_intrinsics: use the ground truth's intrinsics where it has them (default); False
            uses the focal guess even then, keeping the ground-truth poses for scoring (what a
            model is given on photos without calibration, as ``quacamfm eval --focal-guess``).
    """

    def __init__(
        self,
        path: str | Path,
        image_size: int = 224,
        max_side: int = 1024,
        focal_guess: float = 1.2,
        load_gt: bool = True,
        scale_rule: ScaleRule | str = ScaleRule.MEDIAN,
        allow_partial_gt: bool = False,
        gt_intrinsics: bool = True,
    ) -> None:
        folder = Path(path)
        if folder.is_file():
            raise ValueError(f"{folder} is a file, not a folder: give the folder that holds the "
                             f"photos (e.g. {folder.parent})")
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
            h, w = read_image_hw(p)
            if min(h, w) < MIN_PHOTO_SIDE:
                raise ValueError(f"photo {p} is {w} x {h} pixels: too small (the shorter side "
                                 f"must be at least {MIN_PHOTO_SIDE} pixels)")
        _warn_duplicates(photos)
        self.folder = folder
        self.paths = photos
        self.image_size = int(image_size)
        self.max_side = int(max_side)
        self.focal_guess = float(focal_guess)
        self.scale_rule = ScaleRule(scale_rule)
        self.allow_partial_gt = bool(allow_partial_gt)
        self.gt_intrinsics = bool(gt_intrinsics)
        if not self.focal_guess > 0:
            raise ValueError(f"focal_guess must be > 0 (units of the longer image side), got "
                             f"{focal_guess!r}")
        self.gt_source: Path | None = None
        #: cameras of the photos that have ground truth, when only some have (else None)
        self.partial_ground_truth: NamedCameras | None = None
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
        self.partial_ground_truth = None
        if self._gt["kind"] == "npz":
            d = load_npz_arrays(src, required=("gtR", "gtT", "gtFL"),
                                optional=("gtPP", "names"))
            R, T, fl = d["gtR"], d["gtT"], d["gtFL"]
            pp = d["gtPP"] if "gtPP" in d else np.zeros((len(R), 2))
            names = [str(s) for s in d["names"]] if "names" in d else None
            if names is None and len(R) != n:
                msg = (f"{src} has {len(R)} cameras but {self.folder} has {n} photos, and no "
                       "'names' array to match them (matched in sorted-name order)")
                if not self.allow_partial_gt:
                    raise ValueError(msg)
                warnings.warn(f"{msg}: the ground truth is ignored, nothing is scored",
                              stacklevel=3)
                return None
            names = [Path(x).name for x in names] if names else [p.name for p in self.paths]
            have, order = self._matches(names)
            t64, hw = torch.float64, original_hw.to(torch.float64)[have]
            cams = Cameras.from_pytorch3d(
                torch.as_tensor(R[order], dtype=t64), torch.as_tensor(T[order], dtype=t64),
                torch.as_tensor(fl[order], dtype=t64), torch.as_tensor(pp[order], dtype=t64), hw,
            )  # fmt: skip
            return self._complete(src, have, cams)
        named = read_cameras(src)
        have, order = self._matches([Path(x).name for x in named.names])
        sub = named.cameras[torch.tensor(order, dtype=torch.long)].to(torch.float64)
        hw = original_hw.to(torch.float64)[have]
        # intrinsics refer to sub.image_hw; express them for the full-resolution photo
        s = hw.flip(-1) / sub.image_hw.flip(-1)
        cams = Cameras(sub.R_cam_from_world, sub.t_cam_from_world, sub.focal_px * s,
                       sub.principal_px * s, hw)
        return self._complete(src, have, cams)

    def _matches(self, names: list[str]) -> tuple[list[int], list[int]]:
        """Indices of the photos that have a camera in ``names``, and of those cameras."""
        idx = {s: i for i, s in enumerate(names)}
        have = [k for k, p in enumerate(self.paths) if p.name in idx]
        return have, [idx[self.paths[k].name] for k in have]

    def _complete(self, src: Path, have: list[int], cams: Cameras) -> Cameras | None:
        """``cams`` when every photo has a camera; otherwise a warning, ``None``, and
        :attr:`partial_ground_truth` set to the matched photos' cameras (two or more)."""
        if len(have) == len(self.paths):
            return cams
        lost = [p.name for k, p in enumerate(self.paths) if k not in set(have)]
        msg = (f"{src}: no cameras for photos {lost[:5]}{' ...' if len(lost) > 5 else ''} "
               f"({len(lost)} of {len(self.paths)})")
        if not self.allow_partial_gt:
            raise ValueError(msg)
        warnings.warn(f"{msg}: they are predicted but not scored", stacklevel=4)
        if len(have) >= 2:
            self.partial_ground_truth = NamedCameras([self.paths[k].name for k in have], cams)
        return None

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
        if self.gt_intrinsics and cams is not None and cams.focal_px.isfinite().all():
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
        # the crop boxes (loaded-image pixels) in full-resolution pixels: the same per-axis
        # scale as the intrinsics (to_loaded), so keypoints of the photos map exactly
        item["crop_box_px"] = boxes / to_loaded.repeat(1, 2)
        item["focal_guessed"] = guessed
        return item

    def iter_frames(self) -> Iterator[tuple[str, torch.Tensor]]:
        """Yield ``(frame_key, image (3, S, S))`` for every photo."""
        for p in self.paths:
            img, _ = load_rgb(p, self.max_side)
            box = center_square_box(img.height, img.width)
            yield self._frame_key(p), pil_to_tensor(crop_resize(img, box, self.image_size))


def _warn_duplicates(photos: list[Path]) -> None:
    """Warn about byte-identical photos (naming both files)."""
    seen: dict[tuple[int, str], Path] = {}
    for p in photos:
        digest = hashlib.sha256(p.read_bytes()).hexdigest()
        key = (p.stat().st_size, digest)
        if key in seen:
            warnings.warn(f"photos {seen[key]} and {p} are identical files: the same view "
                          "twice (its two predicted poses differ only by the model's error)",
                          stacklevel=3)
        else:
            seen[key] = p
