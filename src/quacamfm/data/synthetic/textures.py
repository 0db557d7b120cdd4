"""Image textures of the procedural preset: the natural-image bank and procedural patterns.

The natural-image bank is a set of 128 x 128 crops of CC0 / public-domain sample photos from
scikit-image's ``skimage.data`` (files ``texture_bank/<family>_<source>_<k>.png``, licences in
``texture_bank/LICENSES.md``, rebuilt by ``benchmarks/tools/make_texture_bank.py``). It ships with
the package, so generation needs no download and its bytes are frozen with the preset version.
Family ``train`` serves the training styles, family ``heldout`` only the held-out renderer style.

Procedural textures (:func:`procedural_texture`) are drawn per scene from the sequence's
generator: value noise at several octaves, stripes, checkers, dots and (held-out only) rings, in
random colours.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
from PIL import Image

__all__ = ["TEXTURE_SIDE", "TEXTURE_FAMILIES", "bank", "bank_names", "procedural_texture",
           "random_texture"]

TEXTURE_SIDE = 128
TEXTURE_FAMILIES = ("train", "heldout")
_DIR = Path(__file__).with_name("texture_bank")
#: procedural pattern kinds per family
_PATTERNS = {"train": ("noise", "stripes", "checker", "dots"), "heldout": ("rings", "noise")}


@functools.cache
def bank(family: str) -> tuple[np.ndarray, ...]:
    """The natural-image textures of ``family`` (sorted by file name), ``(T, T, 3)`` uint8."""
    if family not in TEXTURE_FAMILIES:
        raise ValueError(f"texture family must be one of {TEXTURE_FAMILIES}, got {family!r}")
    files = sorted(_DIR.glob(f"{family}_*.png"))
    if not files:
        raise FileNotFoundError(f"no {family} textures in {_DIR} (the package data is missing; "
                                "reinstall quacamfm)")
    out = []
    for f in files:
        with Image.open(f) as im:
            arr = np.asarray(im.convert("RGB"), dtype=np.uint8)
        if arr.shape != (TEXTURE_SIDE, TEXTURE_SIDE, 3):
            raise ValueError(f"texture {f} has shape {arr.shape}, expected "
                             f"({TEXTURE_SIDE}, {TEXTURE_SIDE}, 3)")
        out.append(arr)
    return tuple(out)


def _value_noise(rng: np.random.Generator, side: int, octaves: int) -> np.ndarray:
    """Tileable value noise in [0, 1], ``(side, side)``."""
    out = np.zeros((side, side))
    amp_sum = 0.0
    for o in range(octaves):
        cells = 2 ** (o + 2)
        grid = rng.uniform(size=(cells, cells))
        x = np.arange(side) * cells / side
        i0 = np.floor(x).astype(int)
        f = x - i0
        f = f * f * (3 - 2 * f)
        i1 = (i0 + 1) % cells
        rows = grid[i0][:, i0] * (1 - f)[None] + grid[i0][:, i1] * f[None]
        rows1 = grid[i1][:, i0] * (1 - f)[None] + grid[i1][:, i1] * f[None]
        layer = rows * (1 - f)[:, None] + rows1 * f[:, None]
        amp = 0.5 ** o
        out += amp * layer
        amp_sum += amp
    return out / amp_sum


def procedural_texture(rng: np.random.Generator, kind: str, side: int = TEXTURE_SIDE
                       ) -> np.ndarray:
    """One tileable procedural texture ``(side, side, 3)`` uint8 of ``kind`` (``noise``,
    ``stripes``, ``checker``, ``dots`` or ``rings``) in two random colours."""
    c1, c2 = rng.uniform(0.05, 0.95, size=(2, 3))
    yy, xx = np.meshgrid(np.arange(side) / side, np.arange(side) / side, indexing="ij")
    if kind == "noise":
        m = _value_noise(rng, side, int(rng.integers(2, 5)))
        m = (m - m.min()) / max(float(np.ptp(m)), 1e-9)
    elif kind == "stripes":
        k = int(rng.integers(2, 9))
        a = rng.integers(0, 3)
        ph = {0: xx, 1: yy, 2: (xx + yy)}[int(a)]
        m = (np.sin(2 * math.pi * k * ph) > rng.uniform(-0.5, 0.5)).astype(float)
    elif kind == "checker":
        k = int(rng.integers(2, 9))
        m = ((np.floor(xx * k) + np.floor(yy * k)) % 2).astype(float)
    elif kind == "dots":
        k = int(rng.integers(3, 9))
        r = rng.uniform(0.15, 0.4)
        fx, fy = (xx * k) % 1 - 0.5, (yy * k) % 1 - 0.5
        m = (np.hypot(fx, fy) < r).astype(float)
    elif kind == "rings":
        k = int(rng.integers(2, 6))
        fx, fy = (xx * k) % 1 - 0.5, (yy * k) % 1 - 0.5
        m = (np.sin(2 * math.pi * rng.uniform(2, 4) * np.hypot(fx, fy)) > 0).astype(float)
    else:
        raise ValueError(f"unknown procedural texture kind {kind!r}")
    img = c1[None, None] * (1 - m[..., None]) + c2[None, None] * m[..., None]
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def random_texture(rng: np.random.Generator, family: str, p_image: float = 0.5,
                   sources: list[str] | None = None) -> np.ndarray:
    """A natural-image texture of ``family`` with probability ``p_image`` (randomly flipped /
    rotated by multiples of 90 degrees and colour-scaled), else a procedural one of the
    family's patterns. ``sources``, if given, gets the texture's origin appended
    (``"image:<file stem>"`` or ``"pattern:<kind>"``)."""
    if rng.uniform() < p_image:
        imgs = bank(family)
        k = int(rng.integers(len(imgs)))
        img = np.rot90(imgs[k], int(rng.integers(4)))
        if rng.uniform() < 0.5:
            img = img[:, ::-1]
        gain = rng.uniform(0.7, 1.3, size=3)
        if sources is not None:
            sources.append(f"image:{bank_names(family)[k]}")
        return np.clip(img.astype(np.float64) * gain, 0, 255).astype(np.uint8).copy()
    kinds = _PATTERNS[family]
    kind = kinds[int(rng.integers(len(kinds)))]
    if sources is not None:
        sources.append(f"pattern:{kind}")
    return procedural_texture(rng, kind)


@functools.cache
def bank_names(family: str) -> tuple[str, ...]:
    """File stems of :func:`bank`'s textures, in the same order."""
    bank(family)
    return tuple(f.stem for f in sorted(_DIR.glob(f"{family}_*.png")))
