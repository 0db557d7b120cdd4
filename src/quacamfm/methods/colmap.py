"""COLMAP baseline: real incremental structure from motion through pycolmap (optional extra
``quacamfm[colmap]``).

:func:`run_colmap` writes the N images of one sample to a temporary folder, extracts SIFT
features and matches them exhaustively on the CPU, and runs COLMAP's incremental mapper. The
largest reconstruction gives the poses (OpenCV ``cam_from_world``, COLMAP's own world frame and
scale -- the metrics are similarity invariant); images it did not register are **failures**
(``valid=False``, which the metrics count as worst-case errors, as the paper counts
non-converged cameras). No reconstruction at all gives all cameras invalid and a warning, never
an exception.

Images, in order of preference (:class:`ColmapPredictor`):

1. the full-resolution files named by ``item["paths"]`` (photo folders);
2. with a dataset root (spec ``colmap:ROOT``), the original frames of a CO3D-layout dataset
   (the synthetic one included) found from ``item["frame_keys"]``
   (``category/sequence/frame_number`` -> ``ROOT/category/sequence/images/frame*.jpg``);
3. otherwise the item's square crops ``item["images"]`` with the crops' intrinsics
   (``focal_px``, ``principal_px``) given to COLMAP as a fixed PINHOLE camera.

COLMAP is deterministic here (one thread, fixed seed), so the K hypotheses are K copies of the
one reconstruction.
"""

from __future__ import annotations

import logging
import re
import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.extras import require
from quacamfm.inference.predictor import Prediction, Predictor, Timer
from quacamfm.io.co3d import load_frame_annotations
from quacamfm.models.base import check_num_hypotheses

from .spec import BuildContext, MethodSpec

__all__ = ["ColmapResult", "run_colmap", "ColmapPredictor", "COLMAP"]

log = logging.getLogger(__name__)


@dataclass
class ColmapResult:
    """Poses of one COLMAP run.

    Attributes:
        R_cam_from_world: ``(N, 3, 3)`` float64 (identity where not registered).
        t_cam_from_world: ``(N, 3)`` float64 (zero where not registered).
        valid: ``(N,)`` bool, registered images.
        num_registered: number of registered images of the chosen (largest) model.
        num_models: reconstructions COLMAP returned.
        time_s: wall time of the whole run.
    """

    R_cam_from_world: np.ndarray
    t_cam_from_world: np.ndarray
    valid: np.ndarray
    num_registered: int
    num_models: int
    time_s: float


def _write_images(images: list[Any], folder: Path) -> list[str]:
    """Copy files / write arrays as PNG into ``folder``; returns the image names in order."""
    from PIL import Image

    names = []
    for k, im in enumerate(images):
        if isinstance(im, str | Path):
            src = Path(im)
            if not src.is_file():
                raise FileNotFoundError(f"image not found: {src}")
            name = f"{k:04d}{src.suffix.lower() or '.jpg'}"
            shutil.copyfile(src, folder / name)
        else:
            a = im.detach().cpu().numpy() if isinstance(im, torch.Tensor) else np.asarray(im)
            if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
                a = np.moveaxis(a, 0, -1)
            if a.dtype != np.uint8:
                a = np.clip(a.astype(np.float64) * 255.0 + 0.5, 0, 255).astype(np.uint8)
            if a.ndim == 3 and a.shape[-1] == 1:
                a = a[..., 0]
            if a.ndim not in (2, 3):
                raise ValueError(f"image {k} must be (H, W[, 3]) or (3, H, W), got {a.shape}")
            name = f"{k:04d}.png"
            Image.fromarray(a).save(folder / name)
        names.append(name)
    return names


def run_colmap(
    images: list[Any],
    intrinsics: tuple[Any, Any] | None = None,
    work_dir: str | Path | None = None,
    max_features: int = 4096,
    num_threads: int = 1,
    seed: int = 0,
) -> ColmapResult:
    """Structure from motion on one sample.

    Args:
        images: N image file paths, or N arrays ``(H, W, 3)`` uint8 / ``(3, H, W)`` float in
            [0, 1] (all the same size when ``intrinsics`` is given).
        intrinsics: ``(focal_px (N, 2), principal_px (N, 2))`` to fix a shared PINHOLE camera
            (the first row is used); ``None`` lets COLMAP estimate one SIMPLE_RADIAL camera per
            image from the image size (EXIF focal when present).
        work_dir: where the database and models go (default: a temporary folder, removed).
        max_features: SIFT features per image. num_threads, seed: COLMAP's; 1 thread and a
            fixed seed make the run repeatable.
    """
    pycolmap = require("pycolmap", "colmap", "the COLMAP baseline (--method colmap)")
    n = len(images)
    if n < 1:
        raise ValueError("run_colmap needs at least one image")
    t_start = time.perf_counter()
    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="quacamfm_colmap_")
        work_dir = tmp.name
    work = Path(work_dir)
    img_dir = work / "images"
    out_dir = work / "sparse"
    log_level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = max(int(log_level), 1)  # COLMAP's warnings, not its progress
    try:
        img_dir.mkdir(parents=True, exist_ok=True)
        out_dir.mkdir(parents=True, exist_ok=True)
        db = work / "database.db"
        if db.exists():
            db.unlink()
        names = _write_images(list(images), img_dir)
        reader = pycolmap.ImageReaderOptions()
        camera_mode = pycolmap.CameraMode.PER_IMAGE
        if intrinsics is not None:
            f = np.asarray(intrinsics[0], dtype=np.float64).reshape(-1, 2)
            c = np.asarray(intrinsics[1], dtype=np.float64).reshape(-1, 2)
            if len(f) != n or len(c) != n or not (np.isfinite(f).all() and (f > 0).all()):
                raise ValueError(f"intrinsics must be (N={n}, 2) focal_px > 0 and principal_px, "
                                 f"got {f.shape} and {c.shape}")
            reader.camera_model = "PINHOLE"
            reader.camera_params = ",".join(f"{v:.6f}" for v in (*f[0], *c[0]))
            camera_mode = pycolmap.CameraMode.SINGLE
        ext = pycolmap.FeatureExtractionOptions()
        ext.use_gpu = False
        ext.num_threads = int(num_threads)
        ext.sift.max_num_features = int(max_features)
        pycolmap.extract_features(db, img_dir, image_names=names, camera_mode=camera_mode,
                                  reader_options=reader, extraction_options=ext,
                                  device=pycolmap.Device.cpu)
        mopt = pycolmap.FeatureMatchingOptions()
        mopt.use_gpu = False
        mopt.num_threads = int(num_threads)
        pycolmap.match_exhaustive(db, matching_options=mopt, device=pycolmap.Device.cpu)
        popt = pycolmap.IncrementalPipelineOptions()
        popt.num_threads = int(num_threads)
        popt.random_seed = int(seed)
        popt.min_model_size = 2
        if intrinsics is not None:
            popt.ba_refine_focal_length = False
            popt.ba_refine_principal_point = False
            popt.ba_refine_extra_params = False
        try:
            models = pycolmap.incremental_mapping(db, img_dir, out_dir, options=popt)
        except Exception as exc:  # COLMAP failures must not crash an evaluation
            warnings.warn(f"COLMAP mapping failed ({exc}); all cameras invalid", RuntimeWarning,
                          stacklevel=2)
            models = {}
        R = np.tile(np.eye(3), (n, 1, 1))
        t = np.zeros((n, 3))
        valid = np.zeros(n, dtype=bool)
        best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)
        if best is None or best.num_reg_images() == 0:
            warnings.warn(f"COLMAP found no model for the {n} images; all cameras invalid",
                          RuntimeWarning, stacklevel=2)
        else:
            index = {name: k for k, name in enumerate(names)}
            for image in best.images.values():
                if not image.has_pose:
                    continue
                k = index.get(image.name)
                if k is None:
                    continue
                pose = image.cam_from_world()
                R[k] = np.asarray(pose.rotation.matrix(), dtype=np.float64)
                t[k] = np.asarray(pose.translation, dtype=np.float64)
                valid[k] = True
        return ColmapResult(R, t, valid, int(valid.sum()), len(models),
                            time.perf_counter() - t_start)
    finally:
        pycolmap.logging.minloglevel = log_level
        if tmp is not None:
            tmp.cleanup()


# ------------------------------------------------------------------ predictor
_FRAME_NUM = re.compile(r"(\d+)(?!.*\d)")


def _frame_number(name: str) -> int | None:
    m = _FRAME_NUM.search(Path(name).stem)
    return int(m.group(1)) if m else None


def resolve_frame_paths(root: str | Path, frame_keys: list[str]) -> list[Path]:
    """``ROOT`` of a CO3D-layout dataset and keys ``category/sequence/frame_number`` -> the
    original image files: the path in ``ROOT/category/frame_annotations.jgz`` when the official
    annotations are there (the synthetic dataset numbers its files ``frame{i+1:06d}.jpg``), else
    the file of ``ROOT/category/sequence/images`` whose name ends with the frame number."""
    root = Path(root)
    out = []
    listing: dict[Path, dict[int, Path]] = {}
    for key in frame_keys:
        parts = str(key).split("/")
        if len(parts) < 3:
            raise ValueError(f"frame key {key!r} is not 'category/sequence/frame_number'")
        cat, seq, num = parts[0], "/".join(parts[1:-1]), parts[-1]
        try:
            num_i = int(num)
        except ValueError:
            raise ValueError(f"frame key {key!r} does not end with a frame number") from None
        folder = root / cat / seq / "images"
        if folder not in listing:
            if not folder.is_dir():
                raise FileNotFoundError(f"image folder not found: {folder} (for frame {key!r})")
            listing[folder] = {n: p for p in sorted(folder.iterdir())
                               if (n := _frame_number(p.name)) is not None}
        files = listing[folder]
        path = _annotated_path(root, cat, seq, num_i) or files.get(num_i)
        if path is None:
            raise FileNotFoundError(f"no image for frame {key!r} in {folder}")
        out.append(path)
    return out


_ANN_CACHE: dict[Path, dict[tuple[str, int], str]] = {}


def _annotated_path(root: Path, cat: str, seq: str, num: int) -> Path | None:
    """Image path of a frame from ``ROOT/cat/frame_annotations.jgz`` (official layout)."""
    ann = root / cat / "frame_annotations.jgz"
    if not ann.is_file():
        return None
    if ann not in _ANN_CACHE:
        frames = load_frame_annotations(ann)
        _ANN_CACHE[ann] = {(str(f["sequence_name"]), int(f["frame_number"])): f["image"]["path"]
                           for f in frames}
    rel = _ANN_CACHE[ann].get((seq, num))
    return None if rel is None else root / rel


class ColmapPredictor(Predictor):
    """COLMAP as a :class:`~quacamfm.inference.predictor.Predictor` (module docstring).

    Args:
        root: dataset root for the original frames (``colmap:ROOT``), or ``None``.
        max_features, num_threads: see :func:`run_colmap`.
    """

    name = "colmap"

    def __init__(self, root: str | Path | None = None, device: str = "cpu",
                 max_features: int = 4096, num_threads: int = 1) -> None:
        super().__init__("cpu")
        require("pycolmap", "colmap", "the COLMAP baseline (--method colmap)")
        self.root = None if root is None else Path(root)
        if self.root is not None and not self.root.is_dir():
            raise FileNotFoundError(f"COLMAP dataset root not found: {self.root}")
        self.needs_images = self.root is None
        self.reads_files = True
        self.max_features, self.num_threads = int(max_features), int(num_threads)
        self.config = {"method": "colmap", "root": None if root is None else str(root),
                       "max_features": self.max_features}

    def _inputs(self, item: dict[str, Any]) -> tuple[list[Any], Any, str]:
        if item.get("paths"):
            return [Path(p) for p in item["paths"]], None, "paths"
        if self.root is not None and item.get("frame_keys"):
            return resolve_frame_paths(self.root, item["frame_keys"]), None, "original"
        if "images" in item:
            intr = None
            if "focal_px" in item and "principal_px" in item:
                intr = (item["focal_px"], item["principal_px"])
            return list(torch.as_tensor(item["images"])), intr, "crops"
        raise ValueError("colmap: the item has no 'paths', no 'images' and no dataset root "
                         "was given (use colmap:ROOT)")

    def predict(self, item: dict[str, Any], num_hypotheses: int,
                generator: torch.Generator, record: bool = False) -> Prediction:
        k = check_num_hypotheses(num_hypotheses)
        self.check_record(record)
        timer = Timer("cpu")
        with timer.section("total"):
            images, intr, source = self._inputs(item)
            res = run_colmap(images, intr, max_features=self.max_features,
                             num_threads=self.num_threads)
        R = torch.as_tensor(res.R_cam_from_world, dtype=torch.float32)
        t = torch.as_tensor(res.t_cam_from_world, dtype=torch.float32)
        v = torch.as_tensor(res.valid)
        n = R.shape[0]
        extra = {"time_backbone_s": 0.0, "time_flow_s": res.time_s,
                 "time_total_s": timer.parts["total"], "num_registered": res.num_registered,
                 "num_models": res.num_models, "image_source": source}
        return Prediction(R[None].expand(k, n, 3, 3).clone(),
                          t[None].expand(k, n, 3).clone(),
                          v[None].expand(k, n).clone(), extra)


def _build(ctx: BuildContext) -> ColmapPredictor:
    return ColmapPredictor(ctx.arg or None, device=ctx.device)


COLMAP = MethodSpec(
    name="colmap",
    description="COLMAP incremental SfM through pycolmap (SIFT, exhaustive matching); "
                "unregistered cameras count as failures",
    build=_build,
    arg="[ROOT]: a CO3D-layout dataset root, to read its original frames",
    extras=(("pycolmap", "colmap"),),
    deterministic=True,
)
