"""RealEstate10K pose dataset (zero-shot evaluation).

Layout under ``root`` (the first one found per sequence is used):

* cameras: ``root/<split>/<seq>.txt`` -- line 1 the video URL, then one line per frame with
  19 numbers: timestamp (microseconds), fx fy cx cy (normalised by image width / height),
  two zeros, a row-major 3x4 world-to-camera ``[R|t]`` in OpenCV axes (PROTOCOL.md);
* images, named ``<timestamp>.png`` or ``.jpg`` (also ``.jpeg``):
  ``root/<split>_images/<seq>/``, else ``root/images/<split>/<seq>/``, else
  ``root/<split>/<seq>/`` (a folder beside the text file), else ``root/frames/<split>/<seq>/``.

Only frames whose image exists are candidates (partial downloads are common); with
``load_images=False`` all frames are candidates and frames without an image get the
intrinsics of ``default_hw``. Sequences with fewer than ``num_frames`` candidates are dropped
and counted in ``stats``. Items: ``num_frames`` frames per sequence drawn once at construction
without replacement with one generator seeded ``seed`` over sequences in sorted order, then
sorted by timestamp (reference = earliest). Intrinsics = normalised values times the image
size, then the centre square crop resized to ``image_size``. Item dicts follow the shared
interface of :mod:`quacamfm.data.co3d` with ``category == "re10k"``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from quacamfm.geometry.canonical import ScaleRule
from quacamfm.io.images import load_rgb, read_image_hw
from quacamfm.io.re10k import parse_re10k_file

from .co3d import build_pose_item
from .transforms import (
    center_square_box,
    crop_intrinsics,
    crop_resize,
    pil_to_tensor,
)

__all__ = ["Re10kDataset", "read_re10k_txt"]

log = logging.getLogger(__name__)

_IMAGE_EXTS = (".png", ".jpg", ".jpeg")


@dataclass
class _Re10kSeq:
    name: str
    timestamps: np.ndarray  # (F,) int64, sorted
    intr_norm: np.ndarray  # (F, 4) fx fy cx cy normalised
    Rt: np.ndarray  # (F, 3, 4) world-to-camera, OpenCV
    image_paths: list[Path | None]


def read_re10k_txt(path: str | Path) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """Parse a RealEstate10K camera file.

    Returns:
        ``(url, timestamps (F,) int64, intrinsics (F, 4) normalised fx fy cx cy,
        cam_from_world (F, 3, 4) OpenCV)``, sorted by timestamp.

    Raises:
        FileNotFoundError / ValueError naming ``path`` (and the line) at fault.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"RealEstate10K camera file not found: {path}")
    url, rows = parse_re10k_file(path)  # validated: 19 finite numbers, unique int timestamps
    rows.sort(key=lambda r: int(r[0]))
    ts = np.array([int(r[0]) for r in rows], dtype=np.int64)
    arr = np.array([r[1] for r in rows], dtype=np.float64)
    return url, ts, arr[:, 0:4], arr[:, 6:18].reshape(-1, 3, 4)


class Re10kDataset(Dataset):
    """RealEstate10K sequences as pose samples (layout in the module docstring).

    Args:
        root: dataset root.
        split: sub-folder name (``"test"``).
        test_list: optional text file of sequence ids (one per line, ``#`` comments).
        num_frames: frames per item.
        image_size: side of the centre square crop.
        seed: seed of the single sampling generator.
        load_images: if False, ``"images"`` is omitted.
        default_hw: (H, W) used for intrinsics of frames without an image
            (``load_images=False`` only); RealEstate10K videos are mostly 360 x 640.
        scale_rule: translation scale rule of the canonical frame.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "test",
        test_list: str | Path | None = None,
        num_frames: int = 10,
        image_size: int = 224,
        seed: int = 0,
        load_images: bool = True,
        default_hw: tuple[int, int] = (360, 640),
        scale_rule: ScaleRule | str = ScaleRule.MEDIAN,
    ) -> None:
        self.root = Path(root)
        cam_dir = self.root / split
        if not cam_dir.is_dir() and any(self.root.glob("*.txt")):
            cam_dir = self.root  # a flat folder of camera files (as the files are distributed)
        if not cam_dir.is_dir():
            raise FileNotFoundError(
                f"RealEstate10K camera folder not found: {cam_dir} (expected ROOT/{split}/*.txt "
                "or camera files directly in ROOT)"
            )
        if num_frames < 1:
            raise ValueError(f"num_frames must be >= 1, got {num_frames}")
        self.split = split
        self.num_frames = int(num_frames)
        self.image_size = int(image_size)
        self.seed = int(seed)
        self.load_images = bool(load_images)
        self.default_hw = (int(default_hw[0]), int(default_hw[1]))
        self.scale_rule = ScaleRule(scale_rule)
        self.stats = {
            "sequences_read": 0,
            "missing_from_test_list": 0,
            "dropped_no_images": 0,
            "dropped_few_frames": 0,
            "sequences_kept": 0,
        }
        files = sorted(cam_dir.glob("*.txt"))
        if test_list is not None:
            tl = Path(test_list)
            if not tl.is_file():
                raise FileNotFoundError(f"RealEstate10K test list not found: {tl}")
            wanted = [
                ln.split("#")[0].strip() for ln in tl.read_text().splitlines()
            ]
            wanted_set = {w for w in wanted if w}
            if not wanted_set:
                raise ValueError(f"test list {tl} names no sequences")
            have = {f.stem for f in files}
            self.stats["missing_from_test_list"] = len(wanted_set - have)
            files = [f for f in files if f.stem in wanted_set]
            if not files:
                raise ValueError(f"none of the sequences of {tl} has a camera file in {cam_dir}")
        if not files:
            raise FileNotFoundError(f"no RealEstate10K camera files (*.txt) in {cam_dir}")

        rng = np.random.default_rng(self.seed)
        self._items: list[tuple[_Re10kSeq, list[int]]] = []
        for f in files:
            self.stats["sequences_read"] += 1
            _, ts, intr, Rt = read_re10k_txt(f)
            paths = self._find_images(f.stem, ts)
            if self.load_images:
                keep = [k for k, p in enumerate(paths) if p is not None]
                if not keep:
                    self.stats["dropped_no_images"] += 1
                    continue
            else:
                keep = list(range(len(ts)))
            if len(keep) < self.num_frames:
                self.stats["dropped_few_frames"] += 1
                continue
            seq = _Re10kSeq(f.stem, ts[keep], intr[keep], Rt[keep], [paths[k] for k in keep])
            pick = rng.choice(len(keep), size=self.num_frames, replace=False)
            self._items.append((seq, sorted(int(k) for k in pick)))
        self.stats["sequences_kept"] = len(self._items)
        log.info("Re10kDataset(%s, split=%s): %s", self.root, split, self.stats)
        if not self._items:
            raise ValueError(f"no usable RealEstate10K sequences under {self.root}: {self.stats}")

    def _find_images(self, seq: str, ts: np.ndarray) -> list[Path | None]:
        cands = [
            self.root / f"{self.split}_images" / seq,
            self.root / "images" / self.split / seq,
            self.root / self.split / seq,
            self.root / "frames" / self.split / seq,
        ]
        for d in cands:
            if d.is_dir():
                files = {p.stem: p for p in d.iterdir() if p.suffix.lower() in _IMAGE_EXTS}
                return [files.get(str(int(t))) for t in ts]
        return [None] * len(ts)

    def __len__(self) -> int:
        return len(self._items)

    @property
    def test_tuples(self) -> list[tuple[str, list[int]]]:
        """``[(sequence, timestamps)]`` of the items."""
        return [(s.name, [int(s.timestamps[k]) for k in ks]) for s, ks in self._items]

    def _load(self, seq: _Re10kSeq, k: int) -> tuple[torch.Tensor | None, tuple[int, int]]:
        p = seq.image_paths[k]
        if self.load_images:
            img, _ = load_rgb(p)
            box = center_square_box(img.height, img.width)
            return pil_to_tensor(crop_resize(img, box, self.image_size)), (img.height, img.width)
        if p is None:
            return None, self.default_hw
        return None, read_image_hw(p)

    def __getitem__(self, index: int) -> dict[str, Any]:
        if isinstance(index, (tuple, list)):
            index, n = int(index[0]), int(index[1])
            if n != self.num_frames:
                raise ValueError(f"items have N={self.num_frames} frames, got N={n}")
        if not 0 <= int(index) < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} items")
        seq, ks = self._items[int(index)]
        imgs, hws = [], []
        for k in ks:
            img, hw = self._load(seq, k)
            if img is not None:
                imgs.append(img)
            hws.append(hw)
        hw = torch.tensor(hws, dtype=torch.float64)  # (N, 2) H, W
        intr = torch.from_numpy(seq.intr_norm[ks])
        focal = intr[:, 0:2] * hw.flip(-1)
        principal = intr[:, 2:4] * hw.flip(-1)
        boxes = torch.tensor([center_square_box(int(h), int(w)) for h, w in hws],
                             dtype=torch.float64)
        f, p = crop_intrinsics(focal, principal, boxes, self.image_size)
        Rt = torch.from_numpy(seq.Rt[ks])
        return build_pose_item(
            Rt[:, :, :3], Rt[:, :, 3], f, p, self.image_size,
            [f"re10k/{seq.name}/{int(seq.timestamps[k])}" for k in ks], seq.name, "re10k",
            images=torch.stack(imgs) if imgs else None, scale_rule=self.scale_rule,
        )  # fmt: skip

    def iter_frames(self) -> Iterator[tuple[str, torch.Tensor]]:
        """Yield ``(frame_key, image (3, S, S))`` for the frames used by the items."""
        for seq, ks in self._items:
            for k in ks:
                img, _ = self._load(seq, k)
                if img is None:
                    if seq.image_paths[k] is None:
                        raise FileNotFoundError(
                            f"no image for RealEstate10K frame {seq.name}/{int(seq.timestamps[k])}"
                            f" under {self.root}"
                        )
                    img, _hw = load_rgb(seq.image_paths[k])
                    img = pil_to_tensor(
                        crop_resize(img, center_square_box(img.height, img.width),
                                    self.image_size)
                    )
                yield f"re10k/{seq.name}/{int(seq.timestamps[k])}", img
