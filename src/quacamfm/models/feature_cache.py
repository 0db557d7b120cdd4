"""Frozen-backbone feature cache: compute every frame's features once, memory-map them after.

On disk a cache is a directory (written atomically: a temporary directory renamed into place)::

    <path>/features.npy   (num_frames, D) float16 or float32 (np.lib.format.open_memmap)
    <path>/index.json     {frame_key: row}
    <path>/meta.json      backbone config (name, weights hash / "embedded:<sha256>", input size,
                          normalisation, scales, grid, feat_dim), image size, crop mode,
                          dataset root, number of frames, dtype, format version

Frame keys are ``"category/sequence_name/frame_number"`` (the shared data interface); a cache
built for mirror augmentation (``data.mirror``) also holds every frame's mirrored crop under the
key followed by ``"|mirror"`` (``quacamfm.data.co3d.MIRROR_SUFFIX``).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.utils import atomic_dir, read_json

__all__ = ["CACHE_VERSION", "CachedFeatureDataset", "FeatureCache", "build_feature_cache"]

CACHE_VERSION = 1
_FEATURES, _INDEX, _META = "features.npy", "index.json", "meta.json"


def _jsonable(obj: Any) -> Any:
    """Round-trip ``obj`` through JSON so comparisons see what the file holds."""
    return json.loads(json.dumps(obj))


class FeatureCache:
    """Read side of a feature cache; open with :meth:`open`.

    ``get(frame_keys) -> (N, D) float32 tensor``. The memory map is opened lazily in each
    process (the object pickles without its data, so DataLoader workers stay cheap).
    """

    def __init__(self, path: str | os.PathLike, index: dict[str, int], meta: dict[str, Any]):
        self.path = Path(path)
        self.index = index
        self.meta = meta
        self._features: np.ndarray | None = None

    # -- opening / validation
    @classmethod
    def open(
        cls,
        path: str | os.PathLike,
        backbone: Any | None = None,
        expect: Mapping[str, Any] | None = None,
    ) -> FeatureCache:
        """Open the cache at ``path``; check it against ``backbone`` and/or ``expect``.

        Args:
            backbone: a :class:`~quacamfm.models.backbones.Backbone` (its ``config()`` must match
                the stored one exactly) or None.
            expect: further meta fields that must match (e.g. ``{"image_size": 224,
                "crop_mode": "center"}``).
        Raises:
            FileNotFoundError: a part of the cache is missing.
            ValueError: the cache is malformed or its meta does not match.
        """
        path = Path(path)
        for part in (_FEATURES, _INDEX, _META):
            if not (path / part).is_file():
                raise FileNotFoundError(f"feature cache {path} incomplete: {path / part} missing")
        meta = read_json(path / _META, "feature cache metadata")
        index = read_json(path / _INDEX, "feature cache index")
        if meta.get("version") != CACHE_VERSION:
            raise ValueError(
                f"feature cache {path} has format version {meta.get('version')!r}, "
                f"expected {CACHE_VERSION}"
            )
        cache = cls(path, {str(k): int(v) for k, v in index.items()}, meta)
        feats = cache.features
        if feats.ndim != 2 or feats.shape[0] != meta["num_frames"] or len(index) != feats.shape[0]:
            raise ValueError(
                f"feature cache {path}: features {feats.shape}, {len(index)} index entries, "
                f"meta says {meta.get('num_frames')} frames"
            )
        cache.check(backbone, expect)
        return cache

    def check(self, backbone: Any | None = None, expect: Mapping[str, Any] | None = None) -> None:
        """Raise ``ValueError`` listing every field where the cache differs from the request."""
        wanted: dict[str, Any] = {}
        if backbone is not None:
            wanted.update({"backbone_config": backbone.config()})
        if expect:
            wanted.update(expect)
        wanted = _jsonable(wanted)
        diffs = []
        for key, value in wanted.items():
            have = self.meta.get(key)
            if key == "backbone_config" and isinstance(have, dict):
                for k in sorted(set(value) | set(have)):
                    if value.get(k) != have.get(k):
                        diffs.append(f"{k}: cache has {have.get(k)!r}, requested {value.get(k)!r}")
            elif have != value:
                diffs.append(f"{key}: cache has {have!r}, requested {value!r}")
        if diffs:
            raise ValueError(
                f"feature cache {self.path} does not match the requested configuration: "
                + "; ".join(diffs)
            )

    # -- data
    @property
    def features(self) -> np.ndarray:
        """The (num_frames, D) memory-mapped array (read-only)."""
        if self._features is None:
            self._features = np.load(self.path / _FEATURES, mmap_mode="r")
        return self._features

    @property
    def feat_dim(self) -> int:
        return int(self.meta["feat_dim"])

    def __len__(self) -> int:
        return len(self.index)

    def __contains__(self, key: str) -> bool:
        return key in self.index

    def get(self, frame_keys: Sequence[str]) -> torch.Tensor:
        """Features of ``frame_keys`` (N keys) as a float32 tensor (N, D)."""
        if isinstance(frame_keys, str):
            raise ValueError("get() takes a list of frame keys, not a single string")
        rows = []
        for key in frame_keys:
            row = self.index.get(key)
            if row is None:
                raise ValueError(f"frame key {key!r} is not in the feature cache {self.path}")
            rows.append(row)
        arr = np.asarray(self.features[np.asarray(rows, dtype=np.int64)], dtype=np.float32)
        return torch.from_numpy(arr.reshape(len(rows), -1))

    def statistics(self, chunk: int = 4096, eps: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-dimension ``(mean, std)`` over every cached frame, float32 ``(D,)``: accumulated in
        float64 over chunks of rows (deterministic); ``eps`` is added to the std so constant
        dimensions stay finite."""
        feats = self.features
        n = feats.shape[0]
        if n < 2:
            raise ValueError(f"feature cache {self.path}: statistics need >= 2 frames, has {n}")
        s1 = np.zeros(feats.shape[1], dtype=np.float64)
        s2 = np.zeros(feats.shape[1], dtype=np.float64)
        for i in range(0, n, chunk):
            block = np.asarray(feats[i : i + chunk], dtype=np.float64)
            s1 += block.sum(axis=0)
            s2 += (block * block).sum(axis=0)
        mean = s1 / n
        var = np.maximum(s2 / n - mean * mean, 0.0) * n / (n - 1)
        std = np.sqrt(var) + eps
        return torch.from_numpy(mean).float(), torch.from_numpy(std).float()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_features"] = None
        return state


def _frame_to_tensor(key: str, image: Any) -> torch.Tensor:
    img = torch.as_tensor(image)
    if img.ndim != 3 or img.shape[0] != 3 or not img.is_floating_point():
        raise ValueError(
            f"iter_frames() gave frame {key!r} as {tuple(img.shape)} {img.dtype}; expected a float "
            "(3, S, S) image in [0, 1]"
        )
    return img.float()


def build_feature_cache(
    dataset: Any,
    backbone: torch.nn.Module,
    path: str | os.PathLike,
    batch_size: int = 64,
    device: str | torch.device = "cpu",
    progress: bool = True,
    dtype: str = "float16",
    overwrite: bool = False,
) -> FeatureCache:
    """Run ``backbone`` once over ``dataset.iter_frames()`` and store the features at ``path``.

    Args:
        dataset: provides ``iter_frames() -> (frame_key, image (3, S, S) float in [0, 1])``;
            optional attributes ``root`` and ``crop_mode`` go into the meta.
        backbone: a :class:`~quacamfm.models.backbones.Backbone` (moved to ``device``, run in eval
            mode without gradients; its train/eval mode is restored afterwards).
        path: cache directory (created atomically).
        dtype: ``"float16"`` (half the disk) or ``"float32"``.
        overwrite: rebuild an existing cache; otherwise an existing cache is opened and must
            match ``backbone`` (``ValueError`` otherwise).
    Returns:
        the opened :class:`FeatureCache`.
    """
    if dtype not in ("float16", "float32"):
        raise ValueError(f"dtype must be 'float16' or 'float32', got {dtype!r}")
    if int(batch_size) < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    path = Path(path)
    crop_mode = getattr(dataset, "crop_mode", None)
    root = getattr(dataset, "root", None)
    if path.exists() and not overwrite:
        return FeatureCache.open(path, backbone=backbone)
    if not hasattr(dataset, "iter_frames"):
        raise ValueError(f"{type(dataset).__name__} has no iter_frames(); cannot cache features")

    device = torch.device(device)
    was_training = backbone.training
    backbone.to(device)
    backbone.eval()
    np_dtype = np.dtype(dtype)
    index: dict[str, int] = {}
    image_size: list[int] | None = None
    feat_dim: int | None = None

    total = getattr(dataset, "num_frames", None)
    frames: Iterable = dataset.iter_frames()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=total if isinstance(total, int) else None, desc="caching features", unit="frame"
        )
    try:
        with atomic_dir(path) as tmp:
            # Features stream into a raw file (count unknown in advance), then into the .npy.
            raw_fd, raw_name = tempfile.mkstemp(prefix=".features.", suffix=".raw", dir=tmp)
            raw_path = Path(raw_name)
            with os.fdopen(raw_fd, "wb") as raw:
                keys: list[str] = []
                imgs: list[torch.Tensor] = []

                def flush() -> None:
                    nonlocal feat_dim
                    if not imgs:
                        return
                    with torch.no_grad():
                        feats = backbone(torch.stack(imgs).to(device)).float().cpu().numpy()
                    if feats.ndim != 2 or feats.shape[0] != len(imgs):
                        raise ValueError(f"backbone returned features of shape {feats.shape}")
                    if not np.isfinite(feats).all():
                        bad = keys[int(np.nonzero(~np.isfinite(feats).all(1))[0][0])]
                        raise ValueError(f"backbone gave non-finite features for frame {bad!r}")
                    if feat_dim is None:
                        feat_dim = feats.shape[1]
                    raw.write(np.ascontiguousarray(feats.astype(np_dtype)).tobytes())
                    for k in keys:
                        index[k] = len(index)
                    if bar is not None:
                        bar.update(len(keys))
                    keys.clear()
                    imgs.clear()

                for key, image in frames:
                    key = str(key)
                    if key in index or key in keys:
                        raise ValueError(f"iter_frames() yielded the frame key {key!r} twice")
                    img = _frame_to_tensor(key, image)
                    if image_size is None:
                        image_size = [int(img.shape[1]), int(img.shape[2])]
                    elif list(img.shape[1:]) != image_size:
                        raise ValueError(
                            f"frame {key!r} has size {tuple(img.shape[1:])}, the first frame "
                            f"{tuple(image_size)}; all cached frames must share one size"
                        )
                    keys.append(key)
                    imgs.append(img)
                    if len(imgs) >= batch_size:
                        flush()
                flush()
            if not index:
                raise ValueError(f"{type(dataset).__name__}.iter_frames() yielded no frames")
            n = len(index)
            src = np.memmap(raw_path, dtype=np_dtype, mode="r", shape=(n, feat_dim))
            dst = np.lib.format.open_memmap(
                tmp / _FEATURES, mode="w+", dtype=np_dtype, shape=(n, feat_dim)
            )
            step = max(1, (1 << 26) // (feat_dim * np_dtype.itemsize))
            for i in range(0, n, step):
                dst[i : i + step] = src[i : i + step]
            dst.flush()
            del dst, src
            raw_path.unlink()
            meta = {
                "version": CACHE_VERSION,
                "backbone_config": backbone.config(),
                "backbone": backbone.config()["backbone"],
                "weights": backbone.config()["weights"],
                "image_size": image_size,
                "crop_mode": None if crop_mode is None else str(crop_mode),
                "dataset_root": None if root is None else str(root),
                "num_frames": n,
                "feat_dim": int(feat_dim),
                "dtype": dtype,
            }
            (tmp / _INDEX).write_text(json.dumps(index) + "\n")
            (tmp / _META).write_text(json.dumps(_jsonable(meta), indent=2) + "\n")
    finally:
        if bar is not None:
            bar.close()
        backbone.train(was_training)
    return FeatureCache.open(path, backbone=backbone)


class CachedFeatureDataset(torch.utils.data.Dataset):
    """Wrap a pose dataset (built with ``load_images=False``) and add cached features.

    Item ``i`` is ``base_dataset[i]`` plus ``"features"``: float32 ``(N, D)``, row ``j`` for
    ``item["frame_keys"][j]``. A frame key absent from the cache raises ``ValueError`` naming it.
    """

    def __init__(self, base_dataset: Any, cache: FeatureCache) -> None:
        self.base = base_dataset
        self.cache = cache

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = dict(self.base[i])
        keys = item.get("frame_keys")
        if keys is None:
            raise ValueError(f"item {i} of {type(self.base).__name__} has no 'frame_keys'")
        item["features"] = self.cache.get(list(keys))
        return item

    def __getattr__(self, name: str) -> Any:
        # Forward dataset attributes (root, crop_mode, ...) to the wrapped dataset.
        if name in ("base", "cache"):
            raise AttributeError(name)
        return getattr(self.base, name)
