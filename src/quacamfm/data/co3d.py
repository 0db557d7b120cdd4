"""CO3Dv2 pose dataset: official layout and the preprocessed ``<category>_<split>.jgz`` form.

Item ``i`` (or key ``(i, N)``) is a dict (the shared data interface):

* ``"images"``: float32 ``(N, 3, S, S)`` RGB in [0, 1] (absent with ``load_images=False``)
* ``"R_cam_from_world"`` ``(N, 3, 3)``, ``"t_cam_from_world"`` ``(N, 3)``: float32, OpenCV
  axes, canonical frame (frame 0 = identity), translations divided by ``"scale"`` (``()``)
* ``"focal_px"``, ``"principal_px"`` ``(N, 2)``: intrinsics of the S x S crop;
  ``"image_hw"`` ``(N, 2)`` = (S, S)
* ``"frame_keys"``: N keys ``"category/sequence_name/frame_number"``; ``"sequence"``,
  ``"category"``: str

Layouts under ``root`` (all paths inside annotations are relative to ``root``):

* official: ``<cat>/frame_annotations.jgz``, ``<cat>/sequence_annotations.jgz``,
  ``<cat>/set_lists/set_lists_<subset>.json``, images and masks where the annotations say;
* preprocessed: ``<cat>_<train|test>.jgz``, a gzipped JSON dict
  ``{sequence_name: [{filepath, R, T, focal_length, principal_point, bbox}, ...]}``
  (already quality-filtered; image size read from the image header).

Only light per-frame metadata is kept in memory; images are read lazily with PIL.
Test split: tuples drawn once at construction with the protocol's single seeded generator
(:func:`quacamfm.data.sampling.protocol_test_tuples`). Train split: item ``(i, N)`` draws N
frames of sequence i with a generator seeded by ``(seed, epoch, i)`` (call :meth:`set_epoch`).

Mirror augmentation (train split, ``mirror=p``): with probability p an item is the left-right
mirror image of its scene, every frame of it flipped and its cameras those of the world mirrored
in x (:func:`quacamfm.geometry.cameras.mirror_x`); its frame keys end in :data:`MIRROR_SUFFIX`,
and :meth:`Co3dDataset.iter_frames` then also yields every mirrored crop, so a feature cache
holds both.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from quacamfm.geometry.cameras import Cameras, mirror_x
from quacamfm.geometry.canonical import ScaleRule, canonicalize
from quacamfm.io.co3d import read_jgz
from quacamfm.io.images import load_mask, load_rgb, read_image_hw
from quacamfm.utils import read_json

from .categories import resolve_categories
from .sampling import item_rng, protocol_test_tuples
from .transforms import (
    apply_color_jitter,
    bbox_from_mask,
    center_square_box,
    crop_intrinsics,
    crop_resize,
    jitter_box,
    pil_to_tensor,
    sample_color_jitter,
    square_box_around,
)

__all__ = ["Co3dDataset", "MIRROR_SUFFIX", "build_pose_item", "read_jgz"]

#: appended to the frame key of a mirrored frame (``category/sequence/frame|mirror``)
MIRROR_SUFFIX = "|mirror"

log = logging.getLogger(__name__)


def build_pose_item(
    R_cv: torch.Tensor,
    t_cv: torch.Tensor,
    focal_px: torch.Tensor,
    principal_px: torch.Tensor,
    image_size: int,
    frame_keys: list[str],
    sequence: str,
    category: str,
    images: torch.Tensor | None = None,
    scale_rule: ScaleRule | str = ScaleRule.MEDIAN,
) -> dict[str, Any]:
    """Assemble an item of the shared interface from raw OpenCV ``cam_from_world`` poses.

    ``R_cv (N, 3, 3)``, ``t_cv (N, 3)`` are canonicalised (frame 0 = reference) with
    :func:`quacamfm.geometry.canonical.canonicalize`; intrinsics ``(N, 2)`` are those of the crop.
    """
    R = torch.as_tensor(R_cv, dtype=torch.float64)
    t = torch.as_tensor(t_cv, dtype=torch.float64)
    try:
        Rc, tc, scale = canonicalize(R, t, ref=0, scale_rule=scale_rule)
    except ValueError as e:
        raise ValueError(f"sequence {category}/{sequence}: {e}") from e
    n = R.shape[0]
    item: dict[str, Any] = {}
    if images is not None:
        item["images"] = images
    item.update(
        {
            "R_cam_from_world": Rc.float(),
            "t_cam_from_world": tc.float(),
            "scale": scale.float().reshape(()),
            "focal_px": torch.as_tensor(focal_px, dtype=torch.float32),
            "principal_px": torch.as_tensor(principal_px, dtype=torch.float32),
            "image_hw": torch.full((n, 2), float(image_size), dtype=torch.float32),
            "frame_keys": list(frame_keys),
            "sequence": sequence,
            "category": category,
        }
    )
    return item


@dataclass
class _Seq:
    """Light per-sequence metadata (PyTorch3D cameras, NDC intrinsics), sorted by file name."""

    category: str
    name: str
    frame_numbers: np.ndarray  # (F,) int64
    image_paths: list[str]  # relative to root
    mask_paths: list[str | None]
    R: np.ndarray  # (F, 3, 3) float64, PyTorch3D row-vector
    T: np.ndarray  # (F, 3)
    focal_ndc: np.ndarray  # (F, 2)
    principal_ndc: np.ndarray  # (F, 2)
    image_hw: np.ndarray  # (F, 2) int, 0 = unknown (read from the image header)
    bbox: np.ndarray  # (F, 4) float, NaN = unknown

    def __len__(self) -> int:
        return len(self.image_paths)


_NUM_RE = re.compile(r"(\d+)")


def _frame_number_from_path(path: str, fallback: int) -> int:
    nums = _NUM_RE.findall(Path(path).stem)
    return int(nums[-1]) if nums else fallback


def _make_seq(category: str, name: str, frames: list[dict[str, Any]]) -> _Seq:
    frames = sorted(frames, key=lambda f: Path(f["image_path"]).name)
    nan4 = [np.nan] * 4

    def arr(key: str, shape: tuple[int, ...]) -> np.ndarray:
        vals = []
        for f in frames:
            v = f.get(key)
            vals.append(np.full(shape, np.nan) if v is None else np.asarray(v, dtype=np.float64))
        out = np.stack(vals).astype(np.float64)
        if out.shape[1:] != shape:
            raise ValueError(f"sequence {category}/{name}: field '{key}' has shape {out.shape[1:]}")
        return out

    return _Seq(
        category=category,
        name=name,
        frame_numbers=np.array([int(f["frame_number"]) for f in frames], dtype=np.int64),
        image_paths=[str(f["image_path"]) for f in frames],
        mask_paths=[f.get("mask_path") for f in frames],
        R=arr("R", (3, 3)),
        T=arr("T", (3,)),
        focal_ndc=arr("focal", (2,)),
        principal_ndc=arr("principal", (2,)),
        image_hw=np.array([f.get("hw") or (0, 0) for f in frames], dtype=np.int64).reshape(-1, 2),
        bbox=np.array([f.get("bbox") or nan4 for f in frames], dtype=np.float64).reshape(-1, 4),
    )


class Co3dDataset(Dataset):
    """CO3Dv2 sequences as sparse-view pose samples (see the module docstring).

    Args:
        root: dataset root.
        categories: ``None`` (seen categories present under root), ``"seen"``, ``"unseen"``,
            ``"all"``, or names. Explicitly named categories must exist.
        split: ``"train"`` or ``"test"`` (``"val"`` also accepted for the official layout).
        subset: set-list name of the official layout (``set_lists_<subset>.json``).
        num_frames: N per item, or ``(min, max)`` for training (an int key then draws N).
        image_size: side S of the square crops.
        crop: ``"center"`` (protocol) or ``"bbox"`` (square around the mask box, expanded by
            ``bbox_expand``; an empty mask falls back to the centre crop).
        augment: crop jitter + colour jitter shared by the sample's frames + random grayscale.
        load_images: if False, ``"images"`` is omitted (targets and intrinsics only).
        seed: protocol seed (test) and base of per-item seeds (train).
        min_frames: drop sequences with fewer frames in the split.
        min_quality: keep sequences with ``viewpoint_quality_score > min_quality`` (official).
        scale_rule: translation scale rule of :func:`canonicalize`.
        layout: ``"auto"``, ``"official"`` or ``"preprocessed"``.
        max_translation: drop sequences with any ``|T| >`` this.
        det_range: drop sequences with any ``det(R)`` outside this range.
        bbox_expand: expansion of the mask box for ``crop="bbox"``.
        max_sequences: keep at most this many sequences per category (the first ones by name
            that pass the filters; ``None``: all), e.g. for training-set-size ablations.
        mirror: probability that a training item is mirrored (module docstring); 0: never,
            and no random draw is made, so every other draw is as without it.

    Attributes:
        stats: counters of what was read and dropped (also logged).
    """

    def __init__(
        self,
        root: str | Path,
        categories: str | Sequence[str] | None = None,
        split: str = "train",
        subset: str = "fewview_dev",
        num_frames: int | tuple[int, int] = 10,
        image_size: int = 224,
        crop: str = "center",
        augment: bool = False,
        load_images: bool = True,
        seed: int = 0,
        min_frames: int = 50,
        min_quality: float = 0.5,
        scale_rule: ScaleRule | str = ScaleRule.MEDIAN,
        layout: str = "auto",
        max_translation: float = 1e5,
        det_range: tuple[float, float] = (0.99, 1.01),
        bbox_expand: float = 1.2,
        max_sequences: int | None = None,
        mirror: float = 0.0,
    ) -> None:
        self.root = Path(root)
        mirror = float(mirror)
        if not 0.0 <= mirror <= 1.0:
            raise ValueError(f"mirror must be a probability in [0, 1], got {mirror}")
        if mirror > 0 and split != "train":
            raise ValueError(f"mirror augmentation is for the train split, not {split!r}")
        self.mirror = mirror
        if max_sequences is not None and (isinstance(max_sequences, bool)
                                          or not isinstance(max_sequences, int)
                                          or max_sequences < 1):
            raise ValueError(f"max_sequences must be None or an integer >= 1, got "
                             f"{max_sequences!r}")
        if not self.root.is_dir():
            raise FileNotFoundError(f"CO3D root not found: {self.root}")
        if split not in ("train", "test", "val"):
            raise ValueError(f"split must be 'train', 'val' or 'test', got {split!r}")
        if crop not in ("center", "bbox"):
            raise ValueError(f"crop must be 'center' or 'bbox', got {crop!r}")
        if layout not in ("auto", "official", "preprocessed"):
            raise ValueError(f"layout must be 'auto', 'official' or 'preprocessed', got {layout!r}")
        if isinstance(num_frames, int):
            if num_frames < 1:
                raise ValueError(f"num_frames must be >= 1, got {num_frames}")
        else:
            lo, hi = (int(v) for v in num_frames)
            if lo < 1 or hi < lo:
                raise ValueError(f"num_frames range must satisfy 1 <= min <= max: {num_frames}")
            num_frames = (lo, hi)
            if split != "train":
                raise ValueError("a num_frames range is only for split='train'")
        if image_size < 1:
            raise ValueError(f"image_size must be >= 1, got {image_size}")
        self.split = split
        self.subset = subset
        self.num_frames = num_frames
        self.image_size = int(image_size)
        self.crop = crop
        self.augment = bool(augment)
        self.load_images = bool(load_images)
        self.seed = int(seed)
        self.min_frames = int(min_frames)
        self.min_quality = float(min_quality)
        self.scale_rule = ScaleRule(scale_rule)
        self.max_translation = float(max_translation)
        self.det_range = (float(det_range[0]), float(det_range[1]))
        self.bbox_expand = float(bbox_expand)
        self.epoch = 0
        self.stats: dict[str, int] = {
            "categories": 0,
            "categories_missing": 0,
            "sequences_read": 0,
            "dropped_low_quality": 0,
            "dropped_nan": 0,
            "dropped_large_T": 0,
            "dropped_bad_rotation": 0,
            "dropped_few_frames": 0,
            "dropped_no_bbox": 0,
            "sequences_kept": 0,
            "frames_kept": 0,
            "longest_sequence": 0,
        }

        explicit = categories is not None
        cats = resolve_categories(categories)
        self._seqs: list[_Seq] = []
        for cat in cats:
            form = self._detect_layout(cat, layout, explicit)
            if form is None:
                self.stats["categories_missing"] += 1
                continue
            self.stats["categories"] += 1
            raw = self._read_official(cat) if form == "official" else self._read_preprocessed(cat)
            kept = 0
            for name in sorted(raw):
                if max_sequences is not None and kept >= max_sequences:
                    self.stats["dropped_max_sequences"] = (
                        self.stats.get("dropped_max_sequences", 0) + 1)
                    continue
                seq = self._filter(cat, name, raw[name])
                if seq is not None:
                    self._seqs.append(seq)
                    kept += 1
        if self.stats["categories"] == 0:
            raise FileNotFoundError(
                f"no CO3D annotations for categories {cats} under {self.root} "
                f"(expected <cat>/frame_annotations.jgz or <cat>_{split}.jgz)"
            )
        self.stats["sequences_kept"] = len(self._seqs)
        self.stats["frames_kept"] = int(sum(len(s) for s in self._seqs))
        log.info("Co3dDataset(%s, split=%s): %s", self.root, split, self.stats)
        if not isinstance(self.num_frames, int) and self._seqs:
            short = min(self._seqs, key=len)
            if len(short) < self.num_frames[1]:
                raise ValueError(
                    f"num_frames={tuple(self.num_frames)} draws up to {self.num_frames[1]} "
                    f"frames, but {short.category}/{short.name} under {self.root} has "
                    f"{len(short)} (min_frames={self.min_frames} keeps it): lower the range's "
                    "upper end (training: data.n_range) or raise min_frames")

        self._tuples: list[tuple[int, list[int]]] | None = None
        if split != "train":
            by_cat: dict[str, dict[str, list[str]]] = {}
            index_of: dict[tuple[str, str], int] = {}
            for i, s in enumerate(self._seqs):
                by_cat.setdefault(s.category, {})[s.name] = [Path(p).name for p in s.image_paths]
                index_of[(s.category, s.name)] = i
            assert isinstance(self.num_frames, int)
            tuples = protocol_test_tuples(by_cat, self.num_frames, self.seed)
            self._tuples = [(index_of[(c, n)], idx) for c, n, idx in tuples]

    # ------------------------------------------------------------------ reading
    def _detect_layout(self, cat: str, layout: str, explicit: bool) -> str | None:
        official = self.root / cat / "frame_annotations.jgz"
        pre = self.root / f"{cat}_{'test' if self.split == 'test' else 'train'}.jgz"
        if layout in ("auto", "official") and official.is_file():
            return "official"
        if layout in ("auto", "preprocessed") and pre.is_file():
            return "preprocessed"
        if explicit:
            want = {
                "auto": f"{official} or {pre}",
                "official": str(official),
                "preprocessed": str(pre),
            }
            raise FileNotFoundError(f"annotation file not found: {want[layout]}")
        return None

    def _read_official(self, cat: str) -> dict[str, list[dict[str, Any]]]:
        cdir = self.root / cat
        set_path = cdir / "set_lists" / f"set_lists_{self.subset}.json"
        set_lists = read_json(set_path, "set list")
        if self.split not in set_lists:
            raise ValueError(f"set list {set_path} has no '{self.split}' split: {list(set_lists)}")
        members = {(str(e[0]), int(e[1])) for e in set_lists[self.split]}
        seq_ann = read_jgz(cdir / "sequence_annotations.jgz")
        quality = {s["sequence_name"]: s.get("viewpoint_quality_score") for s in seq_ann}
        frames = read_jgz(cdir / "frame_annotations.jgz")
        out: dict[str, list[dict[str, Any]]] = {}
        for fa in frames:
            key = (str(fa["sequence_name"]), int(fa["frame_number"]))
            if key not in members:
                continue
            vp = fa.get("viewpoint") or {}
            fmt = vp.get("intrinsics_format", "ndc_isotropic")
            if fmt != "ndc_isotropic":
                raise ValueError(
                    f"{cdir / 'frame_annotations.jgz'}: frame {key} has intrinsics_format "
                    f"{fmt!r}; only 'ndc_isotropic' (CO3Dv2) is supported"
                )
            mask = fa.get("mask") or {}
            out.setdefault(key[0], []).append(
                {
                    "frame_number": key[1],
                    "image_path": fa["image"]["path"],
                    "hw": tuple(fa["image"].get("size") or (0, 0)),
                    "mask_path": mask.get("path"),
                    "R": vp.get("R"),
                    "T": vp.get("T"),
                    "focal": vp.get("focal_length"),
                    "principal": vp.get("principal_point"),
                    "quality": quality.get(key[0]),
                }
            )
        return out

    def _read_preprocessed(self, cat: str) -> dict[str, list[dict[str, Any]]]:
        path = self.root / f"{cat}_{'test' if self.split == 'test' else 'train'}.jgz"
        data = read_jgz(path)
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a dict {{sequence_name: [frames]}}")
        out: dict[str, list[dict[str, Any]]] = {}
        for name, frames in data.items():
            rows = []
            for k, f in enumerate(frames):
                try:
                    rows.append(
                        {
                            "frame_number": _frame_number_from_path(f["filepath"], k),
                            "image_path": f["filepath"],
                            "R": f["R"],
                            "T": f["T"],
                            "focal": f["focal_length"],
                            "principal": f["principal_point"],
                            "bbox": f.get("bbox"),
                            "quality": None,
                        }
                    )
                except KeyError as e:
                    raise ValueError(f"{path}: sequence {name} frame {k} lacks {e}") from e
            out[str(name)] = rows
        return out

    def _filter(self, cat: str, name: str, frames: list[dict[str, Any]]) -> _Seq | None:
        self.stats["sequences_read"] += 1
        self.stats["longest_sequence"] = max(self.stats["longest_sequence"], len(frames))
        q = frames[0].get("quality", None) if frames else None
        is_official = frames and "mask_path" in frames[0]
        if is_official and (q is None or not float(q) > self.min_quality):
            self.stats["dropped_low_quality"] += 1
            return None
        seq = _make_seq(cat, name, frames)
        cams = np.concatenate(
            [seq.R.reshape(len(seq), -1), seq.T, seq.focal_ndc, seq.principal_ndc], axis=1
        )
        if not np.isfinite(cams).all():
            self.stats["dropped_nan"] += 1
            return None
        if (np.abs(seq.T) > self.max_translation).any():
            self.stats["dropped_large_T"] += 1
            return None
        det = np.linalg.det(seq.R)
        if ((det < self.det_range[0]) | (det > self.det_range[1])).any():
            self.stats["dropped_bad_rotation"] += 1
            return None
        if len(seq) < self.min_frames:
            self.stats["dropped_few_frames"] += 1
            return None
        if self.crop == "bbox" and not is_official and np.isnan(seq.bbox).any():
            self.stats["dropped_no_bbox"] += 1
            return None
        return seq

    # ------------------------------------------------------------------ access
    def set_epoch(self, epoch: int) -> None:
        """Set the epoch mixed into the per-item seeds (training sampling and augmentation)."""
        self.epoch = int(epoch)

    @property
    def sequences(self) -> list[tuple[str, str]]:
        """``[(category, sequence_name)]`` of the kept sequences."""
        return [(s.category, s.name) for s in self._seqs]

    @property
    def test_tuples(self) -> list[tuple[str, str, list[int]]] | None:
        """Protocol tuples ``[(category, sequence, frame_numbers)]`` (test/val split)."""
        if self._tuples is None:
            return None
        return [
            (self._seqs[i].category, self._seqs[i].name,
             [int(self._seqs[i].frame_numbers[k]) for k in idx])
            for i, idx in self._tuples
        ]  # fmt: skip

    def __len__(self) -> int:
        return len(self._tuples) if self._tuples is not None else len(self._seqs)

    def _frame_key(self, seq: _Seq, k: int) -> str:
        return f"{seq.category}/{seq.name}/{int(seq.frame_numbers[k])}"

    def _square_box(
        self, seq: _Seq, k: int, hw: tuple[int, int], rng: np.random.Generator | None
    ) -> tuple[int, int, int, int]:
        box = None
        if self.crop == "bbox":
            bb = seq.bbox[k]
            if np.isnan(bb).any():
                mp = seq.mask_paths[k]
                if mp is None:
                    raise ValueError(
                        f"frame {self._frame_key(seq, k)} has no mask path (needed for crop='bbox')"
                    )
                mask = load_mask(self.root / mp)
                bb = bbox_from_mask(mask, 0.4)
                if bb is not None and mask.shape != tuple(hw):
                    sy, sx = hw[0] / mask.shape[0], hw[1] / mask.shape[1]
                    bb = (bb[0] * sx, bb[1] * sy, bb[2] * sx, bb[3] * sy)
            if bb is not None:
                box = square_box_around(bb, self.bbox_expand)
        if box is None:
            box = center_square_box(*hw)
        if rng is not None:
            box = jitter_box(box, rng)
        return box

    def _load_frames(
        self, seq: _Seq, ks: Sequence[int], rng: np.random.Generator | None
    ) -> tuple[torch.Tensor | None, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        imgs, hws, boxes = [], [], []
        for k in ks:
            path = self.root / seq.image_paths[k]
            if self.load_images:
                img, _ = load_rgb(path)
                hw = (img.height, img.width)
            else:
                hw = tuple(int(v) for v in seq.image_hw[k])
                if hw[0] <= 0 or hw[1] <= 0:
                    hw = read_image_hw(path)
            box = self._square_box(seq, k, hw, rng)
            if self.load_images:
                imgs.append(pil_to_tensor(crop_resize(img, box, self.image_size)))
            hws.append(hw)
            boxes.append(box)
        ks = list(ks)
        cams = Cameras.from_pytorch3d(
            torch.from_numpy(seq.R[ks]),
            torch.from_numpy(seq.T[ks]),
            torch.from_numpy(seq.focal_ndc[ks]),
            torch.from_numpy(seq.principal_ndc[ks]),
            torch.tensor(hws, dtype=torch.float64),
        )
        f, p = crop_intrinsics(
            cams.focal_px, cams.principal_px, torch.tensor(boxes, dtype=torch.float64),
            self.image_size,
        )
        images = torch.stack(imgs) if imgs else None
        return images, cams.R_cam_from_world, cams.t_cam_from_world, f, p

    def _resolve_key(self, key: int | tuple[int, int]) -> tuple[int, _Seq, list[int]]:
        n = None
        if isinstance(key, (tuple, list)):
            if len(key) != 2:
                raise ValueError(f"dataset key must be an index or (index, N), got {key!r}")
            index, n = int(key[0]), int(key[1])
        else:
            index = int(key)
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} items")
        if self._tuples is not None:
            si, ks = self._tuples[index]
            if n is not None and n != len(ks):
                raise ValueError(f"test items have N={len(ks)} frames (protocol), got N={n}")
            return index, self._seqs[si], list(ks)
        seq = self._seqs[index]
        rng = item_rng(self.seed, self.epoch, index)
        if n is None:
            if isinstance(self.num_frames, int):
                n = self.num_frames
            else:
                n = int(rng.integers(self.num_frames[0], self.num_frames[1] + 1))
        if n > len(seq) or n < 1:
            raise ValueError(
                f"cannot draw N={n} frames from {seq.category}/{seq.name} ({len(seq)} frames)"
            )
        ks = [int(k) for k in rng.choice(len(seq), size=n, replace=False)]
        return index, seq, ks

    def __getitem__(self, key: int | tuple[int, int]) -> dict[str, Any]:
        index, seq, ks = self._resolve_key(key)
        rng = None
        if self.augment:
            # separate stream from the frame draw: (seed, epoch, index, 1)
            rng = np.random.default_rng([self.seed, self.epoch, index, 1])
        images, R, t, f, p = self._load_frames(seq, ks, rng)
        keys = [self._frame_key(seq, k) for k in ks]
        # a separate stream again, (seed, epoch, index, 2), drawn only when mirroring is on
        if self.mirror > 0 and np.random.default_rng(
                [self.seed, self.epoch, index, 2]).random() < self.mirror:
            R, t, p = mirror_x(R, t, p, float(self.image_size))
            keys = [k + MIRROR_SUFFIX for k in keys]
            if images is not None:
                images = torch.flip(images, dims=[-1])
        if images is not None and rng is not None:
            images = apply_color_jitter(images, sample_color_jitter(rng))
        return build_pose_item(
            R, t, f, p, self.image_size, keys,
            seq.name, seq.category, images=images, scale_rule=self.scale_rule,
        )  # fmt: skip

    def iter_frames(self) -> Iterator[tuple[str, torch.Tensor]]:
        """Yield ``(frame_key, image (3, S, S))`` for every kept frame, deterministic crop; with
        mirroring on, each frame's mirrored crop follows it under its mirrored key."""
        for seq in self._seqs:
            for k in range(len(seq)):
                img, _ = load_rgb(self.root / seq.image_paths[k])
                box = self._square_box(seq, k, (img.height, img.width), None)
                key, crop = self._frame_key(seq, k), pil_to_tensor(
                    crop_resize(img, box, self.image_size))
                yield key, crop
                if self.mirror > 0:
                    yield key + MIRROR_SUFFIX, torch.flip(crop, dims=[-1])
