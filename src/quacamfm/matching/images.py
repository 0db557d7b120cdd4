"""Image loading for the matchers: a path or an array -> float RGB at a chosen size.

Pixel convention (the project's, COLMAP's): continuous coordinates with the top-left image
*corner* at (0, 0), so the centre of pixel ``(row, col)`` is ``(col + 0.5, row + 0.5)``.
A resize from ``(H, W)`` to ``(h, w)`` maps ``x -> x * w / W`` and ``y -> y * h / H`` in
these coordinates, exactly; :func:`to_full_resolution` is its inverse.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LoadedImage", "load_image", "image_hw", "target_size", "to_full_resolution"]


@dataclass
class LoadedImage:
    """An image ready for a feature extractor.

    Attributes:
        rgb: ``(h, w, 3)`` float32 in [0, 1], EXIF orientation applied.
        full_hw: ``(H, W)`` of the full-resolution image (after EXIF orientation): the frame
            the keypoints are returned in.
    """

    rgb: np.ndarray
    full_hw: tuple[int, int]

    @property
    def scale_xy(self) -> tuple[float, float]:
        """``(w / W, h / H)``: full-resolution pixels -> pixels of ``rgb``."""
        h, w = self.rgb.shape[:2]
        return w / self.full_hw[1], h / self.full_hw[0]


def _array_to_rgb(image: Any, what: str) -> np.ndarray:
    try:
        import torch

        if isinstance(image, torch.Tensor):
            image = image.detach().cpu().numpy()
    except ImportError:  # pragma: no cover - torch is a dependency of the package
        pass
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = np.moveaxis(a, 0, -1)  # (C, H, W) -> (H, W, C)
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=-1)
    if a.ndim != 3 or a.shape[-1] != 3 or min(a.shape[:2]) < 1:
        raise ValueError(f"{what}: an image must be (H, W), (H, W, 3) or (3, H, W), "
                         f"got shape {a.shape}")
    if a.dtype == np.uint8:
        return a.astype(np.float32) / 255.0
    a = a.astype(np.float32)
    if not np.isfinite(a).all():
        raise ValueError(f"{what}: the image contains NaN or infinite values")
    return np.clip(a, 0.0, 1.0)


def _open_pil(path: Path, max_side: int | None):
    from PIL import Image, ImageOps, UnidentifiedImageError

    if not path.is_file():
        raise FileNotFoundError(f"image not found: {path}")
    try:
        img = Image.open(path)
        w0, h0 = img.size
        orientation = img.getexif().get(0x0112, 1)
        if max_side is not None and img.format == "JPEG" and max(w0, h0) > 2 * max_side:
            img.draft("RGB", (2 * max_side, 2 * max_side))  # decode reduced, then resize
        img.load()
        img = ImageOps.exif_transpose(img)
        img = img.convert("RGB")
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise ValueError(f"cannot read image {path}: {exc}") from exc
    full_hw = (w0, h0) if orientation in (5, 6, 7, 8) else (h0, w0)
    return img, full_hw


def image_hw(image: Any) -> tuple[int, int]:
    """Full-resolution ``(H, W)`` of a path (EXIF orientation applied) or an array."""
    if isinstance(image, str | Path):
        from PIL import Image

        path = Path(image)
        if not path.is_file():
            raise FileNotFoundError(f"image not found: {path}")
        try:
            with Image.open(path) as img:
                w, h = img.size
                orientation = img.getexif().get(0x0112, 1)
        except OSError as exc:
            raise ValueError(f"cannot read image {path}: {exc}") from exc
        return (w, h) if orientation in (5, 6, 7, 8) else (h, w)
    rgb = _array_to_rgb(image, "image")
    return int(rgb.shape[0]), int(rgb.shape[1])


def target_size(hw: tuple[int, int], max_side: int | None, multiple: int = 1
                ) -> tuple[int, int]:
    """``(h, w)`` with the longer side at most ``max_side`` (never upscaled), each side
    rounded to a multiple of ``multiple`` (at least one multiple)."""
    h, w = int(hw[0]), int(hw[1])
    s = 1.0 if max_side is None else min(1.0, float(max_side) / max(h, w))
    m = max(int(multiple), 1)
    return max(m, int(round(h * s / m)) * m), max(m, int(round(w * s / m)) * m)


def load_image(image: Any, max_side: int | None = None, multiple: int = 1) -> LoadedImage:
    """Load a path or an array and resize it to :func:`target_size`.

    Args:
        image: a file path, or an array ``(H, W[, 3])`` uint8 / ``(3, H, W)`` float in [0, 1]
            (numpy or torch).
        max_side: longer side of the returned image (``None``: full resolution).
        multiple: both sides of the returned image are multiples of this.
    """
    from PIL import Image

    if isinstance(image, str | Path):
        img, full_hw = _open_pil(Path(image), max_side)
        h, w = target_size(full_hw, max_side, multiple)
        if img.size != (w, h):
            img = img.resize((w, h), Image.Resampling.BILINEAR, reducing_gap=3.0)
        return LoadedImage(np.asarray(img, dtype=np.float32) / 255.0, full_hw)
    rgb = _array_to_rgb(image, "image array")
    full_hw = (int(rgb.shape[0]), int(rgb.shape[1]))
    h, w = target_size(full_hw, max_side, multiple)
    if (h, w) != full_hw:
        pil = Image.fromarray(np.round(rgb * 255.0).astype(np.uint8))
        rgb = np.asarray(pil.resize((w, h), Image.Resampling.BILINEAR), np.float32) / 255.0
    return LoadedImage(np.ascontiguousarray(rgb), full_hw)


def to_full_resolution(xy: np.ndarray, loaded: LoadedImage) -> np.ndarray:
    """Keypoints ``(M, 2)`` in pixels of ``loaded.rgb`` -> full-resolution pixels (both in the
    pixel-centre ``(col + 0.5, row + 0.5)`` convention), float64."""
    sx, sy = loaded.scale_xy
    out = np.asarray(xy, dtype=np.float64).reshape(-1, 2).copy()
    out[:, 0] /= sx
    out[:, 1] /= sy
    return out
