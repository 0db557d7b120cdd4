"""Reading image files: header size, 8-bit RGB decode and masks, EXIF orientation applied.

Every loader reads photos through :func:`load_rgb`, so the image the model sees is the photo as
displayed (EXIF orientation applied); :func:`read_image_hw` gives that image's size from the
header alone, so intrinsics converted with it match the pixels the model sees.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image, ImageOps, UnidentifiedImageError

__all__ = ["EXIF_SWAP_ORIENTATIONS", "load_mask", "load_rgb", "read_image_hw"]

#: EXIF orientations (rotations by 90 degrees) that swap the stored width and height
EXIF_SWAP_ORIENTATIONS = (5, 6, 7, 8)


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
    original_hw = (w0, h0) if orientation in EXIF_SWAP_ORIENTATIONS else (h0, w0)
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
                return ((im.width, im.height) if orientation in EXIF_SWAP_ORIENTATIONS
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
