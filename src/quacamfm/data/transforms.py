"""Square crops, exact crop intrinsics, image loading and training augmentation.

Pixel convention: continuous image coordinates with the top-left *corner* of the image at
(0, 0) and pixel ``(i, j)`` covering ``[j, j+1) x [i, i+1)``; the OpenCV projection
``u = fx X/Z + cx`` is expressed in these coordinates. A crop box ``(x0, y0, x1, y1)`` maps
``u -> (u - x0) * S / (x1 - x0)`` when resized to ``S`` pixels, which is exactly what
``PIL.Image.crop`` followed by ``resize`` does. Boxes used for images are integer so the
image and the intrinsics agree exactly. Boxes may extend outside the image: PIL fills the
outside with black.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageOps, UnidentifiedImageError

__all__ = [
    "crop_intrinsics",
    "center_square_box",
    "square_box_around",
    "bbox_from_mask",
    "jitter_box",
    "crop_resize",
    "pil_to_tensor",
    "load_rgb",
    "read_image_hw",
    "load_mask",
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


_EXIF_SWAP = (5, 6, 7, 8)


def _to_rgb8(img: Image.Image) -> Image.Image:
    """Convert any PIL mode (1, L, P, LA, RGBA, I, I;16, F, CMYK, ...) to 8-bit RGB."""
    if img.mode == "RGB":
        return img
    if img.mode in ("I", "F") or img.mode.startswith("I;16"):
        arr = np.asarray(img).astype(np.float64)
        # 16-bit PNGs load as I;16 (or I): map 0..65535 to 0..255.
        if img.mode.startswith("I;16") or arr.max(initial=0) > 255:
            arr = arr / 257.0
        arr = np.clip(np.round(arr), 0, 255).astype(np.uint8)
        return Image.fromarray(arr, mode="L").convert("RGB")
    if img.mode == "P":
        img = img.convert("RGBA")
    return img.convert("RGB")  # alpha dropped (colour channels kept)


def load_rgb(
    path: str | Path, max_side: int | None = None
) -> tuple[Image.Image, tuple[int, int]]:
    """Open an image as 8-bit RGB, EXIF orientation applied, optionally downscaled.

    Large JPEGs are decoded at reduced size with ``Image.draft`` and then ``thumbnail`` so
    the longer side is at most ``max_side``: memory stays bounded.

    Returns:
        ``(image, original_hw)``: the (possibly downscaled) RGB image and the full-resolution
        (H, W) *after* EXIF orientation.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: the file is not a readable image (corrupt / truncated), naming ``path``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image not found: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            img = Image.open(path)
        w0, h0 = img.size
        orientation = img.getexif().get(0x0112, 1)
        if max_side is not None and img.format == "JPEG" and max(w0, h0) > max_side:
            img.draft("RGB", (max_side, max_side))
        img.load()
        img = ImageOps.exif_transpose(img)
        img = _to_rgb8(img)
        if max_side is not None and max(img.size) > max_side:
            img.thumbnail((max_side, max_side), Image.Resampling.LANCZOS)
    except (Image.DecompressionBombWarning, Image.DecompressionBombError):
        raise ValueError(_too_large(path)) from None
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise ValueError(f"cannot read image {path}: {e}") from e
    original_hw = (w0, h0) if orientation in _EXIF_SWAP else (h0, w0)
    return img, original_hw


def read_image_hw(path: str | Path) -> tuple[int, int]:
    """``(H, W)`` of an image from its header (no decode), *after* EXIF orientation: the size
    of the image :func:`load_rgb` returns (its ``original_hw``), which is the image every
    loader gives the model, so intrinsics converted with it match the pixels the model sees
    (a phone photo stored landscape with orientation 6 is reported portrait).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: the file is not a readable image, naming ``path``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image not found: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                orientation = im.getexif().get(0x0112, 1)
                return ((im.width, im.height) if orientation in _EXIF_SWAP
                        else (im.height, im.width))
    except (Image.DecompressionBombWarning, Image.DecompressionBombError):
        raise ValueError(_too_large(path)) from None
    except (UnidentifiedImageError, OSError, SyntaxError) as e:
        raise ValueError(f"cannot read image {path}: {e}") from e


def _too_large(path: Path) -> str:
    """The message of an image above Pillow's decompression-bomb limit (size from the header,
    read with the limit lifted: the header only, nothing is decoded)."""
    size = ""
    old = Image.MAX_IMAGE_PIXELS
    try:
        Image.MAX_IMAGE_PIXELS = None
        with Image.open(path) as im:
            size = f" is {im.width} x {im.height} pixels ({im.width * im.height / 1e6:.0f} Mpx),"
    except (UnidentifiedImageError, OSError, SyntaxError):
        pass
    finally:
        Image.MAX_IMAGE_PIXELS = old
    limit = (old or 0) / 1e6
    return (f"image {path}{size} above the {limit:.0f} Mpx that are read safely (Pillow's "
            "decompression-bomb limit); downscale it first")


def load_mask(path: str | Path) -> np.ndarray:
    """Read a mask image as float ``(H, W)`` in [0, 1]; errors name ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"mask not found: {path}")
    try:
        with Image.open(path) as m:
            arr = np.asarray(m.convert("L"), dtype=np.float32) / 255.0
    except (UnidentifiedImageError, OSError) as e:
        raise ValueError(f"cannot read mask {path}: {e}") from e
    return arr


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
