"""CO3Dv2 loaders (both on-disk forms), crops, protocol sampling, batch sampler, collation."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation
from torch.utils.data import DataLoader

from quacamfm.data.categories import SEEN_CATEGORIES, UNSEEN_CATEGORIES, resolve_categories
from quacamfm.data.co3d import Co3dDataset
from quacamfm.data.collate import collate_poses
from quacamfm.data.sampling import VariableNBatchSampler
from quacamfm.data.transforms import (
    bbox_from_mask,
    center_square_box,
    crop_intrinsics,
    crop_resize,
    pil_to_tensor,
)

H, W = 12, 16  # tiny images
S = 8  # crop size used in the tests


def _write_jgz(path: Path, obj) -> None:
    with gzip.open(path, "wt", encoding="utf-8") as f:
        json.dump(obj, f)


def _cams(rng: np.random.Generator, n: int):
    R = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_matrix()
    T = rng.normal(size=(n, 3)) * 2 + np.array([0, 0, 5.0])
    focal = rng.uniform(1.5, 3.0, size=(n, 2))
    pp = rng.uniform(-0.1, 0.1, size=(n, 2))
    return R, T, focal, pp


def _make_co3d(root: Path, form: str) -> dict:
    """Write a fixture; returns {(cat, seq, frame_number): (R, T, focal, pp)} of every frame."""
    rng = np.random.default_rng(123)
    # name -> (category, n_frames, quality, defect, split)
    spec = {
        "good_a": ("apple", 55, 0.9, None, "train"),
        "lowq": ("apple", 55, 0.3, None, "train"),
        "short": ("apple", 20, 0.9, None, "train"),
        "bigT": ("apple", 55, 0.9, "bigT", "train"),
        "badR": ("apple", 55, 0.9, "badR", "train"),
        "nanR": ("apple", 55, 0.9, "nan", "train"),
        "good_b": ("apple", 52, 0.8, None, "test"),
        "good_c": ("banana", 50, 0.7, None, "test"),
        "good_d": ("banana", 51, 0.7, None, "test"),
    }
    truth = {}
    frames_by_cat: dict[str, list] = {}
    seqs_by_cat: dict[str, list] = {}
    sets_by_cat: dict[str, dict] = {}
    pre: dict[tuple[str, str], dict] = {}
    for name, (cat, n, q, defect, split) in spec.items():
        R, T, focal, pp = _cams(rng, n)
        if defect == "bigT":
            T[7, 1] = 2e5
        elif defect == "badR":
            R[3] = R[3] * 1.1
        elif defect == "nan":
            R[5, 0, 0] = np.nan
        numbers = [3 + 2 * k for k in range(n)]
        write_images = defect is None and q > 0.5 and n >= 50
        seqs_by_cat.setdefault(cat, []).append(
            {"sequence_name": name, "category": cat, "viewpoint_quality_score": q}
        )
        sl = sets_by_cat.setdefault(cat, {"train": [], "val": [], "test": []})
        order = rng.permutation(n)  # annotation order is shuffled on purpose
        for k in order:
            fn = numbers[k]
            img_rel = f"{cat}/{name}/images/frame{fn:06d}.png"
            mask_rel = f"{cat}/{name}/masks/frame{fn:06d}.png"
            if write_images:
                (root / img_rel).parent.mkdir(parents=True, exist_ok=True)
                (root / mask_rel).parent.mkdir(parents=True, exist_ok=True)
                arr = rng.integers(0, 255, size=(H, W, 3), dtype=np.uint8)
                Image.fromarray(arr).save(root / img_rel)
                m = np.zeros((H, W), np.uint8)
                m[3:9, 5:11] = 255
                Image.fromarray(m).save(root / mask_rel)
            truth[(cat, name, fn)] = (R[k], T[k], focal[k], pp[k])
            frames_by_cat.setdefault(cat, []).append(
                {
                    "sequence_name": name,
                    "frame_number": fn,
                    "frame_timestamp": 0.1 * fn,
                    "image": {"path": img_rel, "size": [H, W]},
                    "mask": {"path": mask_rel, "mass": 36},
                    "viewpoint": {
                        "R": R[k].tolist(),
                        "T": T[k].tolist(),
                        "focal_length": focal[k].tolist(),
                        "principal_point": pp[k].tolist(),
                        "intrinsics_format": "ndc_isotropic",
                    },
                }
            )
            sl[split].append([name, fn, img_rel])
            if q > 0.5:  # the preprocessed form is already quality-filtered
                pre.setdefault((cat, split), {}).setdefault(name, []).append(
                    {
                        "filepath": img_rel,
                        "R": R[k].tolist(),
                        "T": T[k].tolist(),
                        "focal_length": focal[k].tolist(),
                        "principal_point": pp[k].tolist(),
                        "bbox": [5, 3, 11, 9],
                    }
                )
    if form == "official":
        for cat in frames_by_cat:
            (root / cat / "set_lists").mkdir(parents=True, exist_ok=True)
            _write_jgz(root / cat / "frame_annotations.jgz", frames_by_cat[cat])
            _write_jgz(root / cat / "sequence_annotations.jgz", seqs_by_cat[cat])
            (root / cat / "set_lists" / "set_lists_fewview_dev.json").write_text(
                json.dumps(sets_by_cat[cat])
            )
    else:
        for (cat, split), d in pre.items():
            _write_jgz(root / f"{cat}_{split}.jgz", d)
        for cat in frames_by_cat:  # a category may have an empty split file
            for split in ("train", "test"):
                if not (root / f"{cat}_{split}.jgz").exists():
                    _write_jgz(root / f"{cat}_{split}.jgz", {})
    return truth


@pytest.fixture(scope="module")
def official(tmp_path_factory):
    root = tmp_path_factory.mktemp("co3d_official")
    return root, _make_co3d(root, "official")


@pytest.fixture(scope="module")
def preprocessed(tmp_path_factory):
    root = tmp_path_factory.mktemp("co3d_pre")
    return root, _make_co3d(root, "preprocessed")


def _expected(truth, keys):
    """Canonical OpenCV poses and crop intrinsics, computed inline (not via Cameras)."""
    F = np.diag([-1.0, -1.0, 1.0])
    Rs, ts, fs, ps = [], [], [], []
    for key in keys:
        cat, seq, fn = key.split("/")
        R, T, f, p = truth[(cat, seq, int(fn))]
        Rs.append(F @ R.T)
        ts.append(F @ T)
        s = min(H, W) / 2
        f_px = f * s
        p_px = np.array([W / 2, H / 2]) - p * s
        x0, y0 = (W - min(H, W)) // 2, (H - min(H, W)) // 2
        k = S / min(H, W)
        fs.append(f_px * k)
        ps.append((p_px - [x0, y0]) * k)
    Rs, ts = np.array(Rs), np.array(ts)
    Rc = Rs @ Rs[0].T
    tc = ts - np.einsum("nij,j->ni", Rc, ts[0])
    scale = np.median(np.linalg.norm(tc, axis=1))
    return Rc, tc / scale, scale, np.array(fs), np.array(ps)


@pytest.mark.parametrize("form", ["official", "preprocessed"])
def test_cameras_and_intrinsics_match_inline_math(form, official, preprocessed):
    root, truth = official if form == "official" else preprocessed
    ds = Co3dDataset(root, categories=["apple"], split="train", num_frames=5, image_size=S)
    assert len(ds) == 1 and ds.sequences == [("apple", "good_a")]
    item = ds[0]
    assert item["images"].shape == (5, 3, S, S) and item["images"].dtype == torch.float32
    assert 0.0 <= item["images"].min() and item["images"].max() <= 1.0
    Rc, tc, scale, f, p = _expected(truth, item["frame_keys"])
    np.testing.assert_allclose(item["R_cam_from_world"].numpy(), Rc, atol=1e-5)
    np.testing.assert_allclose(item["t_cam_from_world"].numpy(), tc, atol=1e-5)
    np.testing.assert_allclose(item["scale"].item(), scale, rtol=1e-5)
    np.testing.assert_allclose(item["focal_px"].numpy(), f, rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"].numpy(), p, rtol=1e-5, atol=1e-5)
    assert item["image_hw"].tolist() == [[S, S]] * 5
    assert len(set(item["frame_keys"])) == 5 and item["category"] == "apple"


def test_image_pixels_are_the_centre_crop(official):
    root, _ = official
    ds = Co3dDataset(root, categories=["apple"], split="train", num_frames=3, image_size=12)
    item = ds[0]
    cat, seq, fn = item["frame_keys"][0].split("/")
    arr = np.asarray(Image.open(root / cat / seq / "images" / f"frame{int(fn):06d}.png"))
    expect = arr[:, 2:14].astype(np.float32) / 255.0  # (12, 12, 3): centre square, no resize
    np.testing.assert_allclose(item["images"][0].permute(1, 2, 0).numpy(), expect, atol=1e-6)


def test_filters_are_counted(official, preprocessed):
    ds = Co3dDataset(official[0], categories=["apple"], split="train", num_frames=5,
                     load_images=False)
    st = ds.stats
    assert st["sequences_read"] == 6
    assert st["dropped_low_quality"] == 1
    assert st["dropped_few_frames"] == 1
    assert st["dropped_large_T"] == 1
    assert st["dropped_bad_rotation"] == 1
    assert st["dropped_nan"] == 1
    assert st["sequences_kept"] == 1 and st["frames_kept"] == 55
    ds2 = Co3dDataset(preprocessed[0], categories=["apple"], split="train", num_frames=5,
                      load_images=False)
    assert ds2.stats["dropped_low_quality"] == 0  # not in the preprocessed file at all
    assert ds2.stats["dropped_few_frames"] == 1 and ds2.stats["sequences_kept"] == 1


@pytest.mark.parametrize("form", ["official", "preprocessed"])
def test_protocol_test_sampling(form, official, preprocessed):
    root, truth = official if form == "official" else preprocessed
    ds = Co3dDataset(root, categories=["banana", "apple"], split="test", num_frames=10,
                     load_images=False)
    assert len(ds) == 3
    # independent re-draw: one generator, categories then sequences sorted, frames by name
    rng = np.random.default_rng(0)
    expect = []
    for cat, seq in [("apple", "good_b"), ("banana", "good_c"), ("banana", "good_d")]:
        numbers = sorted(fn for (c, s, fn) in truth if c == cat and s == seq)
        pick = rng.choice(len(numbers), size=10, replace=False)
        expect.append((cat, seq, sorted(numbers[k] for k in pick)))
    assert ds.test_tuples == expect
    for i, (cat, seq, nums) in enumerate(expect):
        item = ds[i]
        assert item["frame_keys"] == [f"{cat}/{seq}/{n}" for n in nums]
        assert item["frame_keys"][0].endswith(f"/{min(nums)}")  # reference = lowest number
        np.testing.assert_allclose(item["R_cam_from_world"][0].numpy(), np.eye(3), atol=1e-6)
        np.testing.assert_allclose(item["t_cam_from_world"][0].numpy(), 0.0, atol=1e-6)
    again = Co3dDataset(root, categories=["apple", "banana"], split="test", load_images=False)
    assert again.test_tuples == ds.test_tuples
    other = Co3dDataset(root, categories=["apple", "banana"], split="test", seed=1,
                        load_images=False)
    assert other.test_tuples != ds.test_tuples


def test_train_keys_augment_and_epochs(official):
    root, _ = official
    ds = Co3dDataset(root, categories=["apple"], split="train", num_frames=(3, 6),
                     image_size=S, augment=True)
    a, b = ds[(0, 4)], ds[(0, 4)]
    assert a["images"].shape == (4, 3, S, S)
    assert torch.equal(a["images"], b["images"]) and a["frame_keys"] == b["frame_keys"]
    assert 3 <= len(ds[0]["frame_keys"]) <= 6
    ds.set_epoch(1)
    c = ds[(0, 4)]
    assert c["frame_keys"] != a["frame_keys"] or not torch.equal(c["images"], a["images"])
    plain = Co3dDataset(root, categories=["apple"], split="train", num_frames=4, image_size=S)
    d = plain[(0, 4)]
    assert d["frame_keys"] == a["frame_keys"]  # same frame draw stream (seed, epoch, index)
    assert not torch.allclose(d["images"], a["images"])  # augmentation changed pixels
    with pytest.raises(ValueError, match="N=60"):
        plain[(0, 60)]
    # a range that can draw more frames than the shortest kept sequence has is refused up front
    # (before a training run spends its feature caching), naming that sequence
    with pytest.raises(ValueError, match=r"num_frames=\(3, 500\).*apple/.*min_frames"):
        Co3dDataset(root, categories=["apple"], split="train", num_frames=(3, 500),
                    image_size=S, min_frames=3)


def test_bbox_crop_uses_mask(official):
    root, truth = official
    ds = Co3dDataset(root, categories=["apple"], split="train", num_frames=3, image_size=S,
                     crop="bbox", load_images=False)
    item = ds[0]
    # mask box [5, 11) x [3, 9): side 6 * 1.2 -> 7, centre (8, 6) -> box (4.5 -> 4, 2.5 -> 2)
    x0, y0, side = round(8 - 3.5), round(6 - 3.5), 7
    cat, seq, fn = item["frame_keys"][0].split("/")
    _, _, f, p = truth[(cat, seq, int(fn))]
    f_px, p_px = f * 6, np.array([8.0, 6.0]) - p * 6
    np.testing.assert_allclose(item["focal_px"][0].numpy(), f_px * S / side, rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"][0].numpy(), (p_px - [x0, y0]) * S / side,
                               rtol=1e-5, atol=1e-5)


def test_missing_files_are_named(official, tmp_path):
    root, _ = official
    with pytest.raises(FileNotFoundError, match="kiwi"):
        Co3dDataset(root, categories=["kiwi"], split="train")
    # copy the annotations but no images
    (tmp_path / "apple" / "set_lists").mkdir(parents=True)
    for rel in ["frame_annotations.jgz", "sequence_annotations.jgz",
                "set_lists/set_lists_fewview_dev.json"]:
        (tmp_path / "apple" / rel).write_bytes((root / "apple" / rel).read_bytes())
    ds = Co3dDataset(tmp_path, categories=["apple"], split="train", num_frames=3)
    with pytest.raises(FileNotFoundError, match=r"apple/good_a/images/frame\d+\.png"):
        ds[0]
    dsm = Co3dDataset(tmp_path, categories=["apple"], split="train", num_frames=3,
                      crop="bbox", load_images=False)
    with pytest.raises(FileNotFoundError, match=r"masks/frame\d+\.png"):
        dsm[0]
    with pytest.raises(FileNotFoundError, match="set_lists_nope.json"):
        Co3dDataset(tmp_path, categories=["apple"], subset="nope")


def test_corrupt_annotations_are_named(tmp_path):
    from quacamfm.data.co3d import read_jgz

    good = gzip.compress(json.dumps([{"frame_number": i} for i in range(200)]).encode())
    assert read_jgz(_write(tmp_path / "ok.jgz", good))[7] == {"frame_number": 7}
    body = bytearray(good)
    body[20:40] = bytes(20)  # deflate stream damaged, header intact
    for name, data in [("body.jgz", bytes(body)), ("trunc.jgz", good[:30]),
                       ("plain.jgz", b"[1, 2]"), ("notjson.jgz", gzip.compress(b"[1, 2"))]:
        with pytest.raises(ValueError, match=name):
            read_jgz(_write(tmp_path / name, data))
    with pytest.raises(FileNotFoundError, match="missing.jgz"):
        read_jgz(tmp_path / "missing.jgz")


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def test_dataloader_with_workers_and_sampler(official):
    root, _ = official
    ds = Co3dDataset(root, categories=["apple", "banana"], split="test", num_frames=10,
                     image_size=S)
    sampler = VariableNBatchSampler(len(ds), n_range=10, images_per_batch=20, seed=0,
                                    drop_last=False)
    loader = DataLoader(ds, batch_sampler=sampler, num_workers=2, collate_fn=collate_poses)
    batches = list(loader)
    assert [b["images"].shape for b in batches] == [(2, 10, 3, S, S), (1, 10, 3, S, S)]
    keys = sorted(k for b in batches for k in b["sequence"])
    assert keys == ["good_b", "good_c", "good_d"]
    b0 = batches[0]
    assert b0["R_cam_from_world"].shape == (2, 10, 3, 3) and b0["scale"].shape == (2,)
    assert isinstance(b0["frame_keys"], list) and len(b0["frame_keys"][0]) == 10
    direct = ds[ds_index(ds, b0["sequence"][0])]
    torch.testing.assert_close(b0["images"][0], direct["images"])


def ds_index(ds, seq):
    return [t[1] for t in ds.test_tuples].index(seq)


def test_iter_frames(official):
    root, _ = official
    ds = Co3dDataset(root, categories=["banana"], split="test", image_size=S)
    frames = list(ds.iter_frames())
    assert len(frames) == 101 and len({k for k, _ in frames}) == 101
    assert all(img.shape == (3, S, S) for _, img in frames)
    item = ds[0]
    lookup = dict(frames)
    torch.testing.assert_close(lookup[item["frame_keys"][3]], item["images"][3])


# ----------------------------------------------------------------------- crops


def test_crop_intrinsics_projection():
    rng = np.random.default_rng(0)
    for _ in range(20):
        f = rng.uniform(100, 800, 2)
        p = rng.uniform(100, 400, 2)
        x0, y0 = rng.uniform(-50, 200, 2)
        side_w, side_h = rng.uniform(50, 400, 2)
        out = (int(rng.integers(16, 300)), int(rng.integers(16, 300)))
        X = rng.normal(size=3) + [0, 0, 4]
        u = f * X[:2] / X[2] + p  # projection in the original image
        u_crop = (u - [x0, y0]) * [out[1] / side_w, out[0] / side_h]
        f2, p2 = crop_intrinsics(f, p, [x0, y0, x0 + side_w, y0 + side_h], out)
        u2 = f2.double().numpy() * X[:2] / X[2] + p2.double().numpy()
        np.testing.assert_allclose(u2, u_crop, rtol=1e-5, atol=1e-3)
    f2, p2 = crop_intrinsics([100.0, 100.0], [50.0, 40.0], [10, 0, 90, 80], 40)
    assert f2.tolist() == [50.0, 50.0] and p2.tolist() == [20.0, 20.0]  # hand-computed
    with pytest.raises(ValueError):
        crop_intrinsics([1.0, 1.0], [0.0, 0.0], [5, 5, 5, 9], 8)


def test_crop_resize_agrees_with_intrinsics():
    img = np.zeros((30, 40, 3), np.uint8)
    img[12:16, 20:24] = 255  # block centre (22, 14) in continuous coordinates
    box = center_square_box(30, 40)
    assert box == (5, 0, 35, 30)
    t = pil_to_tensor(crop_resize(Image.fromarray(img), box, 15))[0].numpy()
    ys, xs = np.mgrid[0:15, 0:15]
    cx = (t * (xs + 0.5)).sum() / t.sum()
    cy = (t * (ys + 0.5)).sum() / t.sum()
    _, p = crop_intrinsics([1.0, 1.0], [22.0, 14.0], box, 15)  # map the point like a pp
    assert abs(cx - p[0].item()) < 0.2 and abs(cy - p[1].item()) < 0.2


def test_bbox_from_mask():
    m = np.zeros((10, 12))
    m[2:5, 3:9] = 0.5
    m[7, 1] = 0.3  # below the threshold
    assert bbox_from_mask(m, 0.4) == (3, 2, 9, 5)
    assert bbox_from_mask(np.zeros((4, 4))) is None


# ----------------------------------------------------------- sampler / collate


def test_variable_n_batch_sampler():
    s = VariableNBatchSampler(100, n_range=(3, 30), images_per_batch=60, seed=5)
    batches = list(s)
    assert len(batches) == len(s) > 0
    seen = []
    for b in batches:
        ns = {n for _, n in b}
        assert len(ns) == 1
        n = ns.pop()
        assert 3 <= n <= 30 and len(b) * n <= 60 and len(b) == 60 // n
        seen += [i for i, _ in b]
    assert len(seen) == len(set(seen))
    again = list(VariableNBatchSampler(100, (3, 30), 60, seed=5))
    assert again == batches
    s.set_epoch(1)
    assert list(s) != batches
    s.set_epoch(0)
    ranks = [list(VariableNBatchSampler(100, (3, 30), 60, seed=5, rank=r, world_size=3))
             for r in range(3)]
    assert len({len(r) for r in ranks}) == 1
    idx = [i for r in ranks for b in r for i, _ in b]
    assert len(idx) == len(set(idx))
    assert ranks[0][0] == batches[0] and ranks[1][0] == batches[1]
    with pytest.raises(ValueError):
        VariableNBatchSampler(10, (5, 3))


def test_collate_poses():
    a = {"x": torch.zeros(3, 2), "s": torch.tensor(1.0), "name": "a", "k": ["1", "2", "3"]}
    b = {"x": torch.ones(3, 2), "s": torch.tensor(2.0), "name": "b", "k": ["4", "5", "6"]}
    out = collate_poses([a, b])
    assert out["x"].shape == (2, 3, 2) and out["x"][1].sum() == 6
    assert out["s"].tolist() == [1.0, 2.0] and out["name"] == ["a", "b"]
    assert out["k"] == [["1", "2", "3"], ["4", "5", "6"]]
    with pytest.raises(ValueError, match="'x'"):
        collate_poses([a, {**b, "x": torch.ones(4, 2)}])
    with pytest.raises(ValueError):
        collate_poses([])


def test_categories():
    assert len(SEEN_CATEGORIES) == 41 and len(UNSEEN_CATEGORIES) == 10
    assert not set(SEEN_CATEGORIES) & set(UNSEEN_CATEGORIES)
    assert "hydrant" in SEEN_CATEGORIES and "suitcase" in UNSEEN_CATEGORIES
    assert resolve_categories("unseen") == list(UNSEEN_CATEGORIES)
    assert resolve_categories("car,apple") == ["apple", "car"]
    with pytest.raises(ValueError):
        resolve_categories(["nope"], known_only=True)
