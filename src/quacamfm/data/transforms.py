"""Square crops, exact crop intrinsics, image tensors and training augmentation.

Image files are read by :mod:`quacamfm.io.images` (EXIF orientation applied).

Pixel convention: continuous image coordinates with the top-left *corner* of the image at
(0, 0) and pixel ``(i, j)`` covering ``[j, j+1) x [i, i+1)``; the OpenCV projection
``u = fx X/Z + cx`` is expressed in these coordinates. A crop box ``(x0, y0, x1, y1)`` maps
``u -> (u - x0) * S / (x1 - x0)`` when resized to ``S`` pixels, which is exactly what
``PIL.Image.crop`` followed by ``resize`` does. Boxes used for images are integer so the
image and the intrinsics agree exactly. Boxes may extend outside the image: PIL fills the
outside with black.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from PIL import Image

__all__ = [
    "crop_intrinsics",
    "center_square_box",
    "square_box_around",
    "bbox_from_mask",
    "jitter_box",
    "crop_resize",
    "pil_to_tensor",
    "ColorJitterParams",
    "sample_color_jitter",
    "apply_color_jitter",
]


def crop_intrinsics(
    focal_px: torch.Tensor | np.ndarray | Sequence[float],
    principal_px: torch.Tensor | np.ndarray | Sequence[float],
    box_xyxy: torch.Tensor | np.ndarray | Sequence[float],
    out_size: int | tuple[int, int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Intrinsics of a crop ``box_xyxy`` ``(..., 4)`` resized to ``out_size`` (S or (H, W)).

    Args:
        focal_px: ``(..., 2)`` (fx, fy) of the original image, pixels.
        principal_px: ``(..., 2)`` (cx, cy) of the original image, pixels.
        box_xyxy: ``(..., 4)`` (x0, y0, x1, y1) in original pixel coordinates.
        out_size: output side S (square) or (H, W).

    Returns:
        ``(focal_px, principal_px)`` ``(..., 2)`` each, in pixels of the output crop.
    """
    f = torch.as_tensor(focal_px, dtype=torch.float64)
    p = torch.as_tensor(principal_px, dtype=torch.float64)
    b = torch.as_tensor(box_xyxy, dtype=torch.float64)
    if isinstance(out_size, int):
        out_h = out_w = out_size
    else:
        out_h, out_w = out_size
    w = b[..., 2] - b[..., 0]
    h = b[..., 3] - b[..., 1]
    if (w <= 0).any() or (h <= 0).any():
        raise ValueError(f"crop box has non-positive size: {b.tolist()}")
    scale = torch.stack([out_w / w, out_h / h], dim=-1)
    f_new = f * scale
    p_new = (p - b[..., :2]) * scale
    return f_new.float(), p_new.float()


def center_square_box(h: int, w: int) -> tuple[int, int, int, int]:
    """Largest centred square of an ``h x w`` image, integer ``(x0, y0, x1, y1)``."""
    side = min(h, w)
    x0 = (w - side) // 2
    y0 = (h - side) // 2
    return (x0, y0, x0 + side, y0 + side)


def square_box_around(
    bbox_xyxy: Sequence[float], expand: float = 1.2, min_side: int = 1
) -> tuple[int, int, int, int]:
    """Integer square box centred on ``bbox_xyxy`` with side ``expand * max(w, h)``."""
    x0, y0, x1, y1 = (float(v) for v in bbox_xyxy)
    side = max(int(round(max(x1 - x0, y1 - y0) * expand)), min_side)
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    bx0 = int(round(cx - side / 2.0))
    by0 = int(round(cy - side / 2.0))
    return (bx0, by0, bx0 + side, by0 + side)


def bbox_from_mask(mask: np.ndarray, threshold: float = 0.4) -> tuple[int, int, int, int] | None:
    """Tight box ``(x0, y0, x1, y1)`` (exclusive end) of ``mask > threshold``; None if empty.

    ``mask`` is ``(H, W)`` in [0, 1].
    """
    on = np.asarray(mask) > threshold
    if not on.any():
        return None
    rows = np.nonzero(on.any(axis=1))[0]
    cols = np.nonzero(on.any(axis=0))[0]
    return (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)


def jitter_box(
    box_xyxy: Sequence[int],
    rng: np.random.Generator,
    max_shift: float = 0.1,
    scale_range: tuple[float, float] = (0.9, 1.1),
) -> tuple[int, int, int, int]:
    """Randomly shift (up to ``max_shift`` of the side) and rescale a square box; integer."""
    x0, y0, x1, y1 = box_xyxy
    side = x1 - x0
    new_side = max(int(round(side * rng.uniform(*scale_range))), 1)
    cx = (x0 + x1) / 2.0 + rng.uniform(-max_shift, max_shift) * side
    cy = (y0 + y1) / 2.0 + rng.uniform(-max_shift, max_shift) * side
    nx0 = int(round(cx - new_side / 2.0))
    ny0 = int(round(cy - new_side / 2.0))
    return (nx0, ny0, nx0 + new_side, ny0 + new_side)


def crop_resize(img: Image.Image, box_xyxy: Sequence[int], size: int) -> Image.Image:
    """Crop an integer box (black outside the image) and resize to ``size x size`` (bilinear)."""
    box = tuple(int(v) for v in box_xyxy)
    crop = img.crop(box)
    if crop.size != (size, size):
        crop = crop.resize((size, size), resample=Image.Resampling.BILINEAR)
    return crop


def pil_to_tensor(img: Image.Image) -> torch.Tensor:
    """RGB 8-bit PIL image -> float32 ``(3, H, W)`` in [0, 1]."""
    arr = np.asarray(img.convert("RGB"), dtype=np.uint8)
    return torch.from_numpy(arr.copy()).permute(2, 0, 1).float().div_(255.0)


class ColorJitterParams(tuple):
    """``(brightness, contrast, saturation, grayscale)`` factors shared by a sample's frames."""

    __slots__ = ()


def sample_color_jitter(
    rng: np.random.Generator,
    brightness: float = 0.3,
    contrast: float = 0.3,
    saturation: float = 0.3,
    p_gray: float = 0.1,
) -> ColorJitterParams:
    """Draw one set of colour-jitter factors (used for every frame of a sample)."""
    b = float(rng.uniform(1 - brightness, 1 + brightness))
    c = float(rng.uniform(1 - contrast, 1 + contrast))
    s = float(rng.uniform(1 - saturation, 1 + saturation))
    g = bool(rng.uniform() < p_gray)
    return ColorJitterParams((b, c, s, g))


def _gray(x: torch.Tensor) -> torch.Tensor:
    return (0.299 * x[..., 0:1, :, :] + 0.587 * x[..., 1:2, :, :] + 0.114 * x[..., 2:3, :, :])


def apply_color_jitter(images: torch.Tensor, params: ColorJitterParams) -> torch.Tensor:
    """Apply brightness, contrast, saturation, then optional grayscale to ``(..., 3, H, W)``."""
    b, c, s, g = params
    x = (images * b).clamp(0, 1)
    mean = _gray(x).mean(dim=(-3, -2, -1), keepdim=True)
    x = ((x - mean) * c + mean).clamp(0, 1)
    gray = _gray(x)
    x = ((x - gray) * s + gray).clamp(0, 1)
    if g:
        x = _gray(x).expand_as(x).contiguous()
    return x
