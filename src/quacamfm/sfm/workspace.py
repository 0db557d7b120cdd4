"""A temporary COLMAP workspace: the images, a database with cameras, keypoints and matches.

Everything is written under a fresh temporary folder that :class:`Workspace` removes on exit
(also after an exception); nothing is ever written next to the caller's photos. Images given
as paths are copied byte for byte (EXIF kept, so COLMAP reads the EXIF focal) unless their
EXIF orientation is not 1: then the oriented pixels are written as PNG -- the frame the
matchers' keypoints are in -- and the EXIF focal is read from the original file. Arrays are
written as PNG.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quacamfm.matching import Features, Matches, require
from quacamfm.matching.images import load_image

__all__ = ["Workspace", "CameraGuess"]


class CameraGuess:
    """Where a camera's intrinsics come from: ``"given"``, ``"exif"`` or ``"guess"``."""

    GIVEN, EXIF, GUESS = "given", "exif", "guess"


def _orientation(path: Path) -> int:
    from PIL import Image

    with Image.open(path) as img:
        return int(img.getexif().get(0x0112, 1))


def _write_image(image: Any, folder: Path, k: int) -> tuple[str, Path | None]:
    """Write image ``k``; returns its name and the original path whose EXIF holds the focal
    when the written file lost it (oriented copies), else ``None``."""
    from PIL import Image, ImageOps

    if isinstance(image, str | Path):
        src = Path(image)
        if not src.is_file():
            raise FileNotFoundError(f"image not found: {src}")
        if _orientation(src) == 1:
            name = f"{k:04d}{src.suffix.lower() or '.jpg'}"
            shutil.copyfile(src, folder / name)
            return name, None
        name = f"{k:04d}.png"
        with Image.open(src) as img:
            ImageOps.exif_transpose(img).convert("RGB").save(folder / name)
        return name, src
    rgb = load_image(image).rgb
    name = f"{k:04d}.png"
    Image.fromarray(np.round(rgb * 255.0).astype(np.uint8)).save(folder / name)
    return name, None


class Workspace:
    """``with Workspace(images) as ws:`` -- images written, database open; removed on exit.

    Attributes (inside the block): ``root``, ``image_dir``, ``database_path``, ``names``
    (file names in input order), ``image_ids`` (COLMAP ids in input order), ``camera_source``
    (per image: :class:`CameraGuess` value).
    """

    def __init__(self, images: Sequence[Any], camera_model: str = "SIMPLE_RADIAL",
                 intrinsics: tuple[np.ndarray, np.ndarray] | None = None,
                 focal_guess: float = 1.2) -> None:
        self.images = list(images)
        self.camera_model = camera_model
        self.intrinsics = intrinsics
        self.focal_guess = float(focal_guess)
        self._tmp: tempfile.TemporaryDirectory | None = None

    def __enter__(self) -> Workspace:
        pycolmap = require("pycolmap", extra="matching")
        self._tmp = tempfile.TemporaryDirectory(prefix="quacamfm_sfm_")
        try:
            self._setup(pycolmap)
        except BaseException:
            self._tmp.cleanup()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        db = getattr(self, "db", None)
        if db is not None:
            db.close()
        if self._tmp is not None:
            self._tmp.cleanup()

    # ------------------------------------------------------------------ set-up
    def _setup(self, pycolmap: Any) -> None:
        self.root = Path(self._tmp.name)
        self.image_dir = self.root / "images"
        self.image_dir.mkdir()
        self.database_path = self.root / "database.db"
        written = [_write_image(im, self.image_dir, k) for k, im in enumerate(self.images)]
        self.names = [w[0] for w in written]
        self._originals = [w[1] for w in written]
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = self.camera_model
        reader.default_focal_length_factor = self.focal_guess
        # one shared camera when all photos have the same size and EXIF focal (or none): a
        # set taken with one camera, the usual case, and the best-constrained model for few
        # views; else one camera per image
        mode = pycolmap.CameraMode.PER_IMAGE
        if self.intrinsics is None and self._one_camera(pycolmap, reader):
            mode = pycolmap.CameraMode.SINGLE
        pycolmap.Database.open(self.database_path).close()  # creates the tables
        pycolmap.import_images(self.database_path, self.image_dir, mode, self.names, reader)
        self.db = pycolmap.Database.open(self.database_path)
        by_name = {im.name: im for im in self.db.read_all_images()}
        self.image_ids = [int(by_name[n].image_id) for n in self.names]
        self.camera_ids = [int(by_name[n].camera_id) for n in self.names]
        self.camera_source = [CameraGuess.GUESS] * len(self.names)
        for k, (_, original) in enumerate(written):
            cam = self.db.read_camera(self.camera_ids[k])
            if original is not None:  # oriented copy: EXIF focal from the original file
                exif = pycolmap.infer_camera_from_image(original, reader)
                if exif.has_prior_focal_length:
                    cam.params[cam.focal_length_idxs()[0]] = exif.mean_focal_length()
                    cam.has_prior_focal_length = True
                    self.db.update_camera(cam)
            self.camera_source[k] = CameraGuess.EXIF if cam.has_prior_focal_length \
                else CameraGuess.GUESS
        if self.intrinsics is not None:
            self._set_given_intrinsics(pycolmap)

    def _one_camera(self, pycolmap: Any, reader: Any) -> bool:
        keys = set()
        for name, src in zip(self.names, self._originals, strict=True):
            cam = pycolmap.infer_camera_from_image(src or self.image_dir / name, reader)
            f = round(cam.mean_focal_length(), 3) if cam.has_prior_focal_length else None
            keys.add((cam.width, cam.height, f))
        return len(keys) == 1

    def _set_given_intrinsics(self, pycolmap: Any) -> None:
        f = np.asarray(self.intrinsics[0], dtype=np.float64).reshape(-1, 2)
        c = np.asarray(self.intrinsics[1], dtype=np.float64).reshape(-1, 2)
        n = len(self.names)
        if len(f) != n or len(c) != n or not (np.isfinite(f).all() and (f > 0).all()
                                              and np.isfinite(c).all()):
            raise ValueError(f"intrinsics must be focal_px (N={n}, 2) > 0 and principal_px "
                             f"(N, 2), got {f.shape} and {c.shape}")
        for k in range(n):  # PER_IMAGE cameras: each becomes PINHOLE with the given values
            old = self.db.read_camera(self.camera_ids[k])
            cam = pycolmap.Camera.create_from_model_name(old.camera_id, "PINHOLE",
                                                         float(f[k, 0]), old.width, old.height)
            cam.params = np.array([f[k, 0], f[k, 1], c[k, 0], c[k, 1]])
            cam.has_prior_focal_length = True
            self.db.update_camera(cam)
            self.camera_source[k] = CameraGuess.GIVEN

    # ------------------------------------------------------------------ data
    def camera(self, k: int) -> Any:
        return self.db.read_camera(self.camera_ids[k])

    def write_features(self, features: Sequence[Features]) -> None:
        for k, f in enumerate(features):
            cam = self.camera(k)
            if tuple(f.image_hw) != (cam.height, cam.width):
                raise ValueError(f"image {k}: features are for an image of size {f.image_hw} "
                                 f"but the file is {(cam.height, cam.width)} (H, W)")
            self.db.write_keypoints(self.image_ids[k], f.keypoints.astype(np.float32))

    def write_matches(self, matches: dict[tuple[int, int], Matches]) -> None:
        for (i, j), m in matches.items():
            if len(m):
                self.db.write_matches(self.image_ids[i], self.image_ids[j], m.as_array())
