"""Photo folders: EXIF, modes, 16-bit, bad files, downscaling, ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from quacamfm.data.photos import PhotoFolder

S = 8


def _save(path, arr, **kw):
    Image.fromarray(arr).save(path, **kw)


def test_modes_exif_and_skips(tmp_path):
    # EXIF orientation 6: stored 20 wide x 10 high, shown rotated 90 deg clockwise (10 x 20)
    stored = np.zeros((10, 20, 3), np.uint8)
    stored[:, :10] = (255, 0, 0)  # left half red -> top half once rotated
    stored[:, 10:] = (0, 0, 255)
    im = Image.fromarray(stored)
    exif = im.getexif()
    exif[0x0112] = 6
    im.save(tmp_path / "a_rot.jpg", exif=exif, quality=95)
    _save(tmp_path / "b_rgba.png", np.full((12, 12, 4), (10, 200, 30, 128), np.uint8))
    _save(tmp_path / "c_gray.png", np.full((12, 16), 77, np.uint8))
    Image.fromarray(np.full((12, 12), 32896, np.uint16)).save(tmp_path / "d_16bit.png")
    pal = Image.new("P", (12, 12), 1)
    pal.putpalette([0, 0, 0, 9, 90, 200] + [0] * 762)
    pal.save(tmp_path / "e_pal.png")
    (tmp_path / "notes.txt").write_text("not a photo")
    with pytest.warns(UserWarning, match="notes.txt"):
        ds = PhotoFolder(tmp_path, image_size=S, max_side=64)
    assert [p.name for p in ds.paths] == ["a_rot.jpg", "b_rgba.png", "c_gray.png",
                                          "d_16bit.png", "e_pal.png"]
    item = ds[0]
    assert item["images"].shape == (5, 3, S, S) and not ds.has_ground_truth
    assert "R_cam_from_world" not in item and item["focal_guessed"] is True
    assert item["original_hw"][0].tolist() == [20, 10]
    rot = item["images"][0]
    assert rot[0, :3].mean() > 0.8 and rot[2, :3].mean() < 0.2  # top red
    assert rot[2, -3:].mean() > 0.8 and rot[0, -3:].mean() < 0.2  # bottom blue
    np.testing.assert_allclose(item["images"][1, :, 4, 4].numpy(), np.array([10, 200, 30]) / 255,
                               atol=1e-6)
    np.testing.assert_allclose(item["images"][2].numpy(), 77 / 255, atol=1e-6)
    np.testing.assert_allclose(item["images"][3].numpy(), 128 / 255, atol=1e-6)
    np.testing.assert_allclose(item["images"][4, :, 2, 5].numpy(), np.array([9, 90, 200]) / 255,
                               atol=1e-6)
    # guessed intrinsics for the 12 x 16 grey photo: f = 1.2 * 16, pp centre, crop (2,0,14,12)
    np.testing.assert_allclose(item["focal_px"][2].numpy(), [1.2 * 16 * S / 12] * 2, rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"][2].numpy(), [S / 2, S / 2], rtol=1e-5)


def test_bad_files(tmp_path):
    one = tmp_path / "one"
    one.mkdir()
    _save(one / "x.png", np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(ValueError, match="at least 2"):
        PhotoFolder(one)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        PhotoFolder(tmp_path / "nowhere")
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    _save(garbage / "x.png", np.zeros((8, 8, 3), np.uint8))
    _save(garbage / "y.png", np.zeros((8, 8, 3), np.uint8))
    (garbage / "z.jpg").write_bytes(b"\xff\xd8 this is not a jpeg")
    with pytest.raises(ValueError, match="z.jpg"):
        PhotoFolder(garbage)
    trunc = tmp_path / "trunc"
    trunc.mkdir()
    rng = np.random.default_rng(0)
    _save(trunc / "a.jpg", rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    _save(trunc / "b.jpg", rng.integers(0, 255, (64, 64, 3), dtype=np.uint8))
    data = (trunc / "b.jpg").read_bytes()
    (trunc / "b.jpg").write_bytes(data[: len(data) // 2])
    ds = PhotoFolder(trunc, image_size=S, max_side=64)
    with pytest.raises(ValueError, match="b.jpg"):
        ds[0]


def test_huge_photo_downscaled(tmp_path):
    _save(tmp_path / "big.jpg", np.full((2000, 3000, 3), 120, np.uint8), quality=50)
    _save(tmp_path / "small.jpg", np.full((100, 150, 3), 120, np.uint8))
    ds = PhotoFolder(tmp_path, image_size=S, max_side=200)
    item = ds[0]
    assert item["original_hw"][0].tolist() == [2000, 3000]
    # focal guess 1.2 * longer side in any resolution -> same crop focal for both photos
    np.testing.assert_allclose(item["focal_px"][0].numpy(), [1.2 * 3000 * S / 2000] * 2,
                               rtol=2e-2)
    np.testing.assert_allclose(item["focal_px"][1].numpy(), [1.2 * 150 * S / 100] * 2, rtol=1e-5)


def _canonical(Rs, ts):
    Rc = Rs @ Rs[0].T
    tc = ts - np.einsum("nij,j->ni", Rc, ts[0])
    return Rc, tc / np.median(np.linalg.norm(tc, axis=1))


def test_gt_npz_next_to_images(tmp_path):
    img_dir = tmp_path / "images"
    img_dir.mkdir()
    for k in range(3):
        _save(img_dir / f"{k:03d}.png", np.zeros((12, 16, 3), np.uint8))
    rng = np.random.default_rng(1)
    R = Rotation.random(3, random_state=2).as_matrix()
    T = rng.normal(size=(3, 3))
    FL = np.array([[2.0, 2.0], [2.5, 2.5], [3.0, 3.1]])
    np.savez(tmp_path / "gt_cameras.npz", gtR=R, gtT=T, gtFL=FL)
    ds = PhotoFolder(tmp_path, image_size=S, max_side=64)  # descends into images/
    assert ds.gt_source == tmp_path / "gt_cameras.npz"
    item = ds[0]
    F = np.diag([-1.0, -1.0, 1.0])
    Rc, tc = _canonical(np.array([F @ r.T for r in R]), np.array([F @ t for t in T]))
    np.testing.assert_allclose(item["R_cam_from_world"].numpy(), Rc, atol=1e-5)
    np.testing.assert_allclose(item["t_cam_from_world"].numpy(), tc, atol=1e-5)
    np.testing.assert_allclose(item["focal_px"].numpy(), FL * 6 * S / 12, rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"].numpy(), S / 2, rtol=1e-5)
    assert item["focal_guessed"] is False
    # the ground truth's poses with the photo reader's focal guess instead of its intrinsics
    guess = PhotoFolder(tmp_path, image_size=S, max_side=64, focal_guess=0.9,
                        gt_intrinsics=False)[0]
    assert guess["focal_guessed"] is True
    np.testing.assert_allclose(guess["focal_px"].numpy(), 0.9 * 16 * S / 12, rtol=1e-5)
    for key in ("R_cam_from_world", "t_cam_from_world", "principal_px"):
        np.testing.assert_allclose(guess[key].numpy(), item[key].numpy(), atol=1e-5)
    with pytest.raises(ValueError, match="focal_guess must be > 0"):
        PhotoFolder(tmp_path, image_size=S, focal_guess=0.0)
    np.savez(tmp_path / "gt_cameras.npz", gtR=R[:2], gtT=T[:2], gtFL=FL[:2])
    with pytest.raises(ValueError, match="gt_cameras.npz"):
        PhotoFolder(tmp_path, image_size=S)[0]


def test_gt_transforms_json(tmp_path):
    img_dir = tmp_path / "images"
    img_dir.mkdir()
    names = ["0001.png", "0002.png", "0003.png"]
    for n in names:
        _save(img_dir / n, np.zeros((40, 20, 3), np.uint8))  # portrait 20 wide x 40 high
    R_cv = Rotation.random(3, random_state=4).as_matrix()
    t_cv = np.random.default_rng(4).normal(size=(3, 3))
    frames = []
    for k, n in enumerate(names + ["0004.png"]):  # a frame without an image is ignored
        kk = min(k, 2)
        c2w = np.eye(4)
        c2w[:3, :3] = R_cv[kk].T @ np.diag([1.0, -1.0, -1.0])
        c2w[:3, 3] = -R_cv[kk].T @ t_cv[kk]
        frames.append({"file_path": f"images/{n}", "transform_matrix": c2w.tolist()})
    meta = {"fl_x": 30.0, "fl_y": 31.0, "cx": 9.0, "cy": 21.0, "w": 20, "h": 40,
            "frames": frames}
    (tmp_path / "transforms.json").write_text(json.dumps(meta))
    item = PhotoFolder(img_dir, image_size=S, max_side=64)[0]
    Rc, tc = _canonical(R_cv, t_cv)
    np.testing.assert_allclose(item["R_cam_from_world"].numpy(), Rc, atol=1e-5)
    np.testing.assert_allclose(item["t_cam_from_world"].numpy(), tc, atol=1e-5)
    # centre crop of 40 x 20: (0, 10, 20, 30), scale S / 20
    np.testing.assert_allclose(item["focal_px"][0].numpy(), [30 * S / 20, 31 * S / 20], rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"][0].numpy(),
                               [9 * S / 20, (21 - 10) * S / 20], rtol=1e-5)


def test_gt_colmap_model_in_parent(tmp_path):
    img_dir = tmp_path / "images"
    img_dir.mkdir()
    names = ["a.png", "b.png", "c.png"]
    for n in names:
        _save(img_dir / n, np.zeros((24, 32, 3), np.uint8))
    rot = Rotation.random(3, random_state=9)
    t_cv = np.random.default_rng(9).normal(size=(3, 3))
    model = tmp_path / "sparse" / "0"
    model.mkdir(parents=True)
    # PINHOLE camera stated for a 64 x 48 image: intrinsics scale by 0.5 for our 32 x 24 photos
    (model / "cameras.txt").write_text("# c\n1 PINHOLE 64 48 50 52 30 22\n")
    lines = []
    for k in [2, 0, 1]:
        x, y, z, w = rot[k].as_quat()  # scipy is XYZW; COLMAP writes WXYZ
        lines += [f"{k + 1} {w} {x} {y} {z} {t_cv[k, 0]} {t_cv[k, 1]} {t_cv[k, 2]} 1 {names[k]}",
                  ""]
    (model / "images.txt").write_text("\n".join(lines) + "\n")
    (model / "points3D.txt").write_text("")
    ds = PhotoFolder(img_dir, image_size=S, max_side=64)
    assert ds.gt_source == model
    item = ds[0]
    Rc, tc = _canonical(rot.as_matrix(), t_cv)
    np.testing.assert_allclose(item["R_cam_from_world"].numpy(), Rc, atol=1e-5)
    np.testing.assert_allclose(item["t_cam_from_world"].numpy(), tc, atol=1e-5)
    # full res (24, 32): f = (25, 26), pp = (15, 11); crop (4, 0, 28, 24), scale S / 24
    np.testing.assert_allclose(item["focal_px"][1].numpy(), [25 * S / 24, 26 * S / 24], rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"][1].numpy(), [11 * S / 24, 11 * S / 24],
                               rtol=1e-5)
