"""Rebuild the natural-image texture bank of the procedural synthetic preset.

The bank (``src/quacamfm/data/synthetic/texture_bank/*.png``, 128 x 128 RGB crops) is cut from
sample photos that ship inside scikit-image's ``skimage.data`` module, each CC0 or public domain
(licences in ``texture_bank/LICENSES.md``, read from the skimage docstrings). It is committed to the
repository, so generating a dataset needs neither scikit-image nor a download, and the bytes
are frozen with the preset version. Run once (``pip install scikit-image``) to regenerate::

    python benchmarks/tools/make_texture_bank.py src/quacamfm/data/synthetic/texture_bank

Crops are fixed (no randomness): for every source, a few square windows at fixed relative
positions and sizes, resized to 128 x 128 with PIL's Lanczos filter.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

#: source name -> (family, licence note). family "train" is used by the training styles,
#: "heldout" only by the held-out renderer style.
SOURCES = {
    "astronaut": ("train", "NASA Great Images database, public domain"),
    "brick": ("train", "CC0Textures Bricks25, CC0"),
    "camera": ("train", "Lav Varshney, CC0"),
    "coins": ("train", "Brooklyn Museum, no known copyright restrictions"),
    "grass": ("train", "CC0Textures, CC0"),
    "gravel": ("train", "CC0Textures Gravel04, CC0"),
    "rocket": ("train", "SpaceX, released into the public domain"),
    "hubble_deep_field": ("train", "NASA, public domain"),
    "text": ("train", "Wikipedia, public domain"),
    "chelsea": ("heldout", "Stefan van der Walt, CC0"),
    "coffee": ("heldout", "Rachel Michetti, CC0"),
    "horse": ("heldout", "Andreas Preuss, CC0"),
}
#: crop windows: (relative centre y, x, relative side)
WINDOWS = ((0.5, 0.5, 0.9), (0.3, 0.3, 0.45), (0.7, 0.7, 0.45), (0.3, 0.7, 0.35))
SIDE = 128


def main() -> None:
    import skimage.data as skd

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    lines = ["# Natural-image textures of the procedural synthetic preset", "",
             "128 x 128 crops of sample photos shipped by scikit-image (`skimage.data`), made by",
             "`benchmarks/tools/make_texture_bank.py`. Family `train` textures are used by the",
             "training styles, `heldout` ones only by the held-out renderer style.", "",
             "| file prefix | family | source and licence |", "|---|---|---|"]
    for name, (family, lic) in SOURCES.items():
        img = np.asarray(getattr(skd, name)())
        if img.ndim == 2:
            img = np.stack([img] * 3, axis=-1)
        img = img[..., :3]
        if img.dtype != np.uint8:  # e.g. boolean masks
            img = (img.astype(np.float64) / max(float(img.max()), 1e-9) * 255).astype(np.uint8)
        H, W = img.shape[:2]
        for k, (cy, cx, rs) in enumerate(WINDOWS):
            s = int(rs * min(H, W))
            y0 = int(np.clip(cy * H - s / 2, 0, H - s))
            x0 = int(np.clip(cx * W - s / 2, 0, W - s))
            crop = Image.fromarray(img[y0:y0 + s, x0:x0 + s]).resize((SIDE, SIDE), Image.LANCZOS)
            crop.save(args.out / f"{family}_{name}_{k}.png", optimize=True)
        lines.append(f"| `{family}_{name}_*` | {family} | skimage.data.{name}: {lic} |")
    (args.out / "LICENSES.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
