"""Tests of quacamfm.models.feature_cache with a fake in-memory pose dataset."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
import torch

from quacamfm.models.backbones import build_backbone
from quacamfm.models.feature_cache import CachedFeatureDataset, FeatureCache, build_feature_cache

torch.set_num_threads(1)

S = 32


class FakePoseDataset(torch.utils.data.Dataset):
    """Implements the shared interface: items with frame keys, ``iter_frames()``, ``__len__``."""

    def __init__(self, n_seq=3, n_frames=5, seed=0, load_images=False, fail_after=None):
        g = torch.Generator().manual_seed(seed)
        self.root = "/fake/co3d"
        self.crop_mode = "center"
        self.load_images = load_images
        self.fail_after = fail_after
        self.frames: dict[str, torch.Tensor] = {}
        self.sequences = []
        for s in range(n_seq):
            keys = [f"apple/seq{s}/{10 * f + 1}" for f in range(n_frames)]
            for k in keys:
                self.frames[k] = torch.rand(3, S, S, generator=g)
            self.sequences.append(keys)

    def __len__(self):
        return len(self.sequences)

    def __getitem__(self, i):
        keys = self.sequences[i]
        n = len(keys)
        item = {
            "R_cam_from_world": torch.eye(3).expand(n, 3, 3).clone(),
            "t_cam_from_world": torch.zeros(n, 3),
            "scale": torch.tensor(1.0),
            "focal_px": torch.full((n, 2), 40.0),
            "principal_px": torch.full((n, 2), S / 2),
            "image_hw": torch.full((n, 2), float(S)),
            "frame_keys": list(keys),
            "sequence": f"seq{i}",
            "category": "apple",
        }
        if self.load_images:
            item["images"] = torch.stack([self.frames[k] for k in keys])
        return item

    def iter_frames(self):
        for j, (k, img) in enumerate(self.frames.items()):
            if self.fail_after is not None and j >= self.fail_after:
                raise RuntimeError("disk on fire")
            yield k, img


def reference_features(backbone, dataset, batch_size):
    """Features computed directly, in the same batches as the cache builder."""
    keys = list(dataset.frames)
    out = []
    with torch.no_grad():
        for i in range(0, len(keys), batch_size):
            out.append(backbone(torch.stack([dataset.frames[k] for k in keys[i : i + batch_size]])))
    return keys, torch.cat(out)


@pytest.fixture
def tiny():
    return build_backbone("tiny_cnn", grid=2, scales=(1.0, 0.5))


@pytest.mark.parametrize("dtype", ["float32", "float16"])
def test_cache_round_trip_exact(tmp_path, tiny, dtype):
    ds = FakePoseDataset()
    path = tmp_path / "cache"
    cache = build_feature_cache(ds, tiny, path, batch_size=4, progress=False, dtype=dtype)
    keys, ref = reference_features(tiny, ds, 4)
    ref = ref.to(getattr(torch, dtype)).float()
    assert len(cache) == 15 and cache.feat_dim == tiny.feat_dim == 128
    got = cache.get(keys)
    assert got.dtype == torch.float32 and got.shape == (15, 128)
    assert torch.equal(got, ref)
    # Arbitrary order / subset, reopened from disk.
    reopened = FeatureCache.open(path, backbone=tiny)
    sub = [keys[7], keys[0], keys[14]]
    assert torch.equal(reopened.get(sub), ref[[7, 0, 14]])
    # The files: one .npy of the requested dtype, index in iteration order, meta.
    arr = np.load(path / "features.npy")
    assert arr.dtype == np.dtype(dtype) and arr.shape == (15, 128)
    index = json.loads((path / "index.json").read_text())
    assert index == {k: i for i, k in enumerate(keys)}
    meta = json.loads((path / "meta.json").read_text())
    assert meta["backbone"] == "tiny_cnn" and meta["weights"] == "random:seed=0"
    assert meta["num_frames"] == 15 and meta["image_size"] == [S, S]
    assert meta["crop_mode"] == "center" and meta["dataset_root"] == "/fake/co3d"
    assert meta["backbone_config"]["grid"] == 2
    assert meta["backbone_config"]["scales"] == [1.0, 0.5]
    assert meta["dtype"] == dtype
    # Nothing but the cache directory is left behind (no temporary files).
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]
    assert sorted(p.name for p in path.iterdir()) == ["features.npy", "index.json", "meta.json"]


def test_cache_refuses_mismatched_config(tmp_path, tiny):
    ds = FakePoseDataset(n_seq=1, n_frames=3)
    path = tmp_path / "cache"
    build_feature_cache(ds, tiny, path, progress=False)
    with pytest.raises(ValueError, match="grid"):
        FeatureCache.open(path, backbone=build_backbone("tiny_cnn", grid=1, scales=(1.0, 0.5)))
    with pytest.raises(ValueError, match="weights"):
        FeatureCache.open(
            path, backbone=build_backbone("tiny_cnn", grid=2, scales=(1.0, 0.5), seed=1)
        )
    with pytest.raises(ValueError, match="scales"):
        FeatureCache.open(path, backbone=build_backbone("tiny_cnn", grid=2))
    with pytest.raises(ValueError, match="crop_mode"):
        FeatureCache.open(path, backbone=tiny, expect={"crop_mode": "bbox"})
    with pytest.raises(ValueError, match="image_size"):
        FeatureCache.open(path, expect={"image_size": [224, 224]})
    # Building again onto an existing cache with another config is refused, not overwritten.
    with pytest.raises(ValueError, match="grid"):
        build_feature_cache(ds, build_backbone("tiny_cnn", scales=(1.0, 0.5)), path, progress=False)
    # Same config: the existing cache is reused; overwrite=True rebuilds it with the new one.
    assert len(build_feature_cache(ds, tiny, path, progress=False)) == 3
    other = build_backbone("tiny_cnn", scales=(1.0, 0.5))
    cache = build_feature_cache(ds, other, path, progress=False, overwrite=True)
    assert cache.meta["backbone_config"]["grid"] == 1


def test_build_failure_leaves_nothing(tmp_path, tiny):
    ds = FakePoseDataset(fail_after=7)
    with pytest.raises(RuntimeError, match="disk on fire"):
        build_feature_cache(ds, tiny, tmp_path / "cache", batch_size=4, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_build_rejects_bad_frames(tmp_path, tiny):
    ds = FakePoseDataset(n_seq=1, n_frames=2)
    dup = list(ds.frames.items())
    ds.iter_frames = lambda: iter(dup + dup[:1])
    with pytest.raises(ValueError, match="apple/seq0/1"):
        build_feature_cache(ds, tiny, tmp_path / "c1", progress=False)
    ds.iter_frames = lambda: iter([("apple/seq0/1", torch.rand(S, S, 3).numpy().astype("uint8"))])
    with pytest.raises(ValueError, match="apple/seq0/1"):
        build_feature_cache(ds, tiny, tmp_path / "c2", progress=False)
    ds.iter_frames = lambda: iter([])
    with pytest.raises(ValueError, match="no frames"):
        build_feature_cache(ds, tiny, tmp_path / "c3", progress=False)
    assert list(tmp_path.iterdir()) == []


def test_cached_feature_dataset(tmp_path, tiny):
    ds = FakePoseDataset()
    cache = build_feature_cache(
        ds, tiny, tmp_path / "cache", batch_size=64, progress=False, dtype="float32"
    )
    keys, ref = reference_features(tiny, ds, 64)
    wrapped = CachedFeatureDataset(ds, cache)
    assert len(wrapped) == 3 and wrapped.crop_mode == "center"
    item = wrapped[1]
    assert item["frame_keys"] == ds.sequences[1] and "images" not in item
    rows = [keys.index(k) for k in item["frame_keys"]]
    assert item["features"].shape == (5, 128)
    assert torch.equal(item["features"], ref[rows])
    assert item["category"] == "apple" and item["R_cam_from_world"].shape == (5, 3, 3)
    # The cache pickles without its memory map (DataLoader workers) and still reads the same.
    clone = pickle.loads(pickle.dumps(CachedFeatureDataset(ds, cache)))
    assert torch.equal(clone[1]["features"], item["features"])


def test_missing_frame_key_is_named(tmp_path, tiny):
    small = FakePoseDataset(n_seq=2, n_frames=3)
    cache = build_feature_cache(small, tiny, tmp_path / "cache", progress=False)
    bigger = FakePoseDataset(n_seq=3, n_frames=3)
    wrapped = CachedFeatureDataset(bigger, cache)
    wrapped[0]
    with pytest.raises(ValueError, match="apple/seq2/1"):
        wrapped[2]
    with pytest.raises(ValueError, match="not in the feature cache"):
        cache.get(["nope/x/0"])


def test_open_incomplete_cache(tmp_path, tiny):
    path = tmp_path / "cache"
    build_feature_cache(FakePoseDataset(n_seq=1, n_frames=2), tiny, path, progress=False)
    (path / "index.json").unlink()
    with pytest.raises(FileNotFoundError, match="index.json"):
        FeatureCache.open(path)
