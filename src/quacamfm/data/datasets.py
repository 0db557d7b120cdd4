"""One way to name a dataset and build a split of it, shared by training and evaluation.

Dataset specs (``KIND:ROOT[:CATEGORIES]``, parsed by :func:`parse_dataset_spec`):

* ``synthetic:ROOT[:seen|unseen|all]`` -- the generated CO3D-format dataset (categories below);
  the CO3D "at least 50 frames" filter is relaxed to ``N`` unless ``min_frames`` is given;
* ``co3d:ROOT[:seen|unseen|all|cat1,cat2]`` -- CO3Dv2 (official or preprocessed layout);
* ``re10k:ROOT`` -- RealEstate10K (zero-shot);
* ``photos:FOLDER`` -- a folder of photos with ground-truth cameras, test split only
  (:class:`~quacamfm.data.photos.PhotoFolder`; one item of ``N`` photos, :class:`PhotoSubset`).

:func:`build_dataset` ``(spec, split, num_frames, ...)`` builds any split of a spec; the trainer
calls it with ``split="train"`` and an ``(min, max)`` frame range, the evaluation harness with
``split="test"`` and one ``N``.

Synthetic categories (:func:`synthetic_categories`, the one rule for every split): explicit
names are used as given; ``seen`` (the default), ``unseen`` and ``all`` are the lists the
generator wrote to ``ROOT/synth_meta.json``. A root without ``synth_meta.json`` falls back to the
generator's :data:`~quacamfm.data.synthetic.shapes.SEEN_CATEGORIES` /
``UNSEEN_CATEGORIES`` that are present under the root for the split (a ``ROOT/<category>``
folder or a preprocessed ``ROOT/<category>_<train|test>.jgz``); if none is present the error
names ``synth_meta.json``. On every dataset written by ``quacamfm synth`` both give the same
categories (its seen list is always the generator's seen categories it rendered).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.geometry.canonical import canonicalize
from quacamfm.utils import read_json

from .co3d import Co3dDataset
from .photos import PhotoFolder
from .re10k import Re10kDataset
from .synthetic.shapes import ALL_CATEGORIES, SEEN_CATEGORIES, UNSEEN_CATEGORIES

__all__ = [
    "CATEGORY_SETS",
    "DATASET_KINDS",
    "SPLITS",
    "DatasetSpec",
    "PhotoSubset",
    "build_dataset",
    "items_per_category",
    "parse_dataset_spec",
    "synthetic_categories",
]

DATASET_KINDS = ("synthetic", "co3d", "re10k", "photos")
#: named category selections of a synthetic spec
CATEGORY_SETS = ("seen", "unseen", "all")
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class DatasetSpec:
    """A parsed dataset spec (see the module docstring): ``categories`` is ``None`` (the
    default: the seen categories), a selection string (``"seen"``, ``"cat1,cat2"``) or names."""

    kind: str
    root: Path
    categories: str | tuple[str, ...] | None = None

    def __str__(self) -> str:
        cats = self.categories
        if cats is not None and not isinstance(cats, str):
            cats = ",".join(cats)
        tail = f":{cats}" if cats else ""
        return f"{self.kind}:{self.root}{tail}"


def parse_dataset_spec(spec: str) -> DatasetSpec:
    """``"co3d:/data/co3d:unseen"`` -> :class:`DatasetSpec`; errors name the spec or path."""
    s = str(spec).strip()
    kind, sep, rest = s.partition(":")
    kind = kind.strip().lower()
    if not sep or not rest:
        raise ValueError(f"dataset spec {spec!r} must look like KIND:PATH with KIND one of "
                         f"{list(DATASET_KINDS)} (e.g. co3d:/data/co3d:seen)")
    if kind not in DATASET_KINDS:
        raise ValueError(f"unknown dataset kind {kind!r} in {spec!r}; expected one of "
                         f"{list(DATASET_KINDS)}")
    root, cats = Path(rest), None
    if not root.exists() and ":" in rest and kind in ("synthetic", "co3d"):
        head, _, tail = rest.rpartition(":")
        root, cats = Path(head), tail.strip()
        if not cats:
            raise ValueError(f"empty category selection in dataset spec {spec!r}")
        if kind == "synthetic" and cats.lower() not in CATEGORY_SETS:
            raise ValueError(f"synthetic category selection must be one of {CATEGORY_SETS}, "
                             f"got {cats!r} in {spec!r}")
    if not root.exists():
        raise FileNotFoundError(f"dataset path not found: {root} (from spec {spec!r})")
    return DatasetSpec(kind, root, cats)


def _meta_categories(meta_path: Path, which: str) -> list[str]:
    meta = read_json(meta_path, "synthetic dataset metadata")

    def get(key: str) -> list[str]:
        for k in (key, f"{key}_categories"):
            if k in meta:
                return [str(c) for c in meta[k]]
        cats = meta.get("categories")
        if isinstance(cats, dict) and key in cats:
            return [str(c) for c in cats[key]]
        raise ValueError(f"{meta_path} lists no '{key}' categories (keys: {sorted(meta)})")

    if which == "all":
        return sorted(set(get("seen")) | set(get("unseen")))
    return get(which)


def synthetic_categories(
    root: str | Path, which: str | Sequence[str] | None = None, split: str = "test"
) -> list[str] | Sequence[str]:
    """Categories of a synthetic dataset for ``split`` (the rule in the module docstring).

    ``which``: ``None``/``"seen"``, ``"unseen"``, ``"all"``, or category names (returned as
    given). Raises ``FileNotFoundError`` naming ``synth_meta.json`` when the root has neither
    the metadata nor any of the generator's categories.
    """
    if which is not None and not (isinstance(which, str) and which.lower() in CATEGORY_SETS):
        return which
    root = Path(root)
    which = (which or "seen").lower()
    meta_path = root / "synth_meta.json"
    if meta_path.is_file():
        return _meta_categories(meta_path, which)
    known = {"seen": SEEN_CATEGORIES, "unseen": UNSEEN_CATEGORIES, "all": ALL_CATEGORIES}[which]
    suffix = "test" if split == "test" else "train"
    present = [c for c in known
               if (root / c).is_dir() or (root / f"{c}_{suffix}.jgz").is_file()]
    if not present:
        raise FileNotFoundError(
            f"synthetic dataset metadata not found: {meta_path}, and none of the {which} "
            f"categories {list(known)} is under {root} (generate a dataset with "
            "`quacamfm synth OUT --preset tiny`)"
        )
    return present


def _call_supported(cls: Callable, **kwargs: Any) -> Any:
    """Call ``cls`` with the keyword arguments its signature accepts (others dropped)."""
    params = inspect.signature(cls).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return cls(**kwargs)
    return cls(**{k: v for k, v in kwargs.items() if k in params})


def _frames(num_frames: int | Sequence[int]) -> int | tuple[int, int]:
    if isinstance(num_frames, int | np.integer):
        return int(num_frames)
    lo, hi = (int(v) for v in num_frames)
    return lo, hi


def build_dataset(
    spec: str | DatasetSpec,
    split: str,
    num_frames: int | Sequence[int],
    image_size: int = 224,
    load_images: bool = True,
    seed: int = 0,
    **options: Any,
) -> torch.utils.data.Dataset:
    """The ``split`` (``"train"``, ``"val"`` or ``"test"``) of a dataset spec.

    ``num_frames``: ``N`` frames per item, or a ``(min, max)`` range drawn per batch (training,
    CO3D-format datasets). ``seed``: the dataset's seed (protocol sampling of the test tuples,
    per-item frame draws). ``options`` go to the dataset class (e.g. ``min_frames``,
    ``subset``, ``crop``, ``augment``, ``layout``).
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    ds = spec if isinstance(spec, DatasetSpec) else parse_dataset_spec(spec)
    frames = _frames(num_frames)
    common = {"num_frames": frames, "image_size": int(image_size),
              "load_images": bool(load_images), "seed": int(seed)}
    if ds.kind in ("co3d", "synthetic"):
        cats: Any = ds.categories
        if ds.kind == "synthetic":
            cats = synthetic_categories(ds.root, ds.categories, split)
            options.setdefault("min_frames", frames if isinstance(frames, int) else frames[1])
        return Co3dDataset(ds.root, categories=cats, split=split, **common, **options)
    if ds.kind == "re10k":
        return Re10kDataset(ds.root, split=split, **common, **options)
    if split != "test":
        raise ValueError(f"a photos dataset has only a test split, got split={split!r} for {ds}")
    if not isinstance(frames, int):
        raise ValueError(f"a photos dataset needs one frame count N, got {num_frames!r}")
    folder = _call_supported(PhotoFolder, path=ds.root, image_size=int(image_size), **options)
    return PhotoSubset(folder, frames, int(seed))


class PhotoSubset(torch.utils.data.Dataset):
    """One item of ``N`` photos of a :class:`~quacamfm.data.photos.PhotoFolder` with ground
    truth: ``N`` frames drawn without replacement with ``numpy.random.default_rng(seed)``,
    sorted by file name (reference = first), re-canonicalised on the subset."""

    def __init__(self, folder: Any, num_frames: int, seed: int = 0) -> None:
        if not getattr(folder, "has_ground_truth", False):
            raise ValueError(f"photo folder {getattr(folder, 'folder', '?')} has no ground-truth "
                             "cameras (gt_cameras.npz, transforms.json or a COLMAP model)")
        self.folder = folder
        self.full = folder[0]
        total = int(self.full["R_cam_from_world"].shape[0])
        if num_frames > total:
            raise ValueError(f"photo folder {getattr(folder, 'folder', '?')} has {total} photos, "
                             f"fewer than N={num_frames}")
        pick = np.random.default_rng(seed).choice(total, size=num_frames, replace=False)
        self.index = sorted(int(k) for k in pick)
        self.test_tuples = [("photos", str(self.full.get("sequence")), self.index)]

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i: int) -> dict[str, Any]:
        if i != 0:
            raise IndexError(f"index {i} out of range for 1 item")
        full, idx, total = self.full, self.index, int(self.full["R_cam_from_world"].shape[0])
        item: dict[str, Any] = {}
        for k, v in full.items():
            if isinstance(v, torch.Tensor) and v.ndim >= 1 and v.shape[0] == total:
                item[k] = v[idx]
            elif isinstance(v, list) and len(v) == total:
                item[k] = [v[j] for j in idx]
            else:
                item[k] = v
        # the folder's canonical frame is that of its first photo: redo it for the subset
        R, t, scale = canonicalize(item["R_cam_from_world"].double(),
                                   item["t_cam_from_world"].double(), ref=0)
        item["R_cam_from_world"], item["t_cam_from_world"] = R.float(), t.float()
        item["scale"] = (scale * torch.as_tensor(full.get("scale", 1.0))).float().reshape(())
        return item


def items_per_category(dataset: Any, max_per_category: int | None) -> list[int]:
    """Item indices, at most ``max_per_category`` per category (categories from the dataset's
    ``test_tuples`` when it has them, else the first items), in dataset order; ``None``: all."""
    n = len(dataset)
    if max_per_category is None:
        return list(range(n))
    if max_per_category < 1:
        raise ValueError(f"max_sequences must be >= 1, got {max_per_category}")
    tuples = getattr(dataset, "test_tuples", None)
    cats = [t[0] if len(t) == 3 else "all" for t in tuples] if tuples else None
    if cats is None or len(cats) != n:
        return list(range(min(n, max_per_category)))
    seen: dict[str, int] = {}
    keep = []
    for i, c in enumerate(cats):
        if seen.get(c, 0) < max_per_category:
            seen[c] = seen.get(c, 0) + 1
            keep.append(i)
    return keep
