"""COLMAP baseline: real SfM on a small rendered, richly textured scene with known cameras."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("pycolmap", reason="needs the colmap extra: pip install 'quacamfm[colmap]'")
cv2 = pytest.importorskip("cv2", reason="needs the guidance extra (OpenCV): "
                          "pip install 'quacamfm[guidance]'")

from quacamfm.evaluation.metrics import accuracy, pairwise_errors  # noqa: E402
from quacamfm.methods.colmap import ColmapPredictor, resolve_frame_paths, run_colmap  # noqa: E402


def _look_at(eye, target):
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, (0.0, -1.0, 0.0))
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])  # OpenCV: rows are the camera axes in world coords
    return R, -R @ eye


def _render(R, t, K, H, W, tex, extent=4.0):
    """Ray cast an open box corner: the planes x=0, y=0, z=0 over [0, extent]^2, textured."""
    j, i = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    d = np.stack([(j - K[0, 2]) / K[0, 0], (i - K[1, 2]) / K[1, 1], np.ones_like(j)], -1) @ R
    o = -R.T @ t
    depth = np.full((H, W), np.inf)
    img = np.full((H, W), 0.5, np.float32)
    for ax in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -o[ax] / d[..., ax]
        uv = (o + s[..., None] * d)[..., [a for a in range(3) if a != ax]] / extent
        hit = (s > 0) & (uv >= 0).all(-1) & (uv < 1).all(-1) & (s < depth)
        px = (uv * (tex[ax].shape[0] - 1)).astype(np.float32)
        val = cv2.remap(tex[ax], px[..., 0], px[..., 1], cv2.INTER_LINEAR)
        img = np.where(hit, val, img)
        depth = np.where(hit, s, depth)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _scene(n=8, H=240, W=320, seed=0):
    rng = np.random.default_rng(seed)
    tex = []
    for _ in range(3):
        tx = sum(w * cv2.GaussianBlur(rng.uniform(0, 1, (512, 512)).astype(np.float32), (0, 0), s)
                 for s, w in ((1.0, 0.5), (3.0, 0.3), (8.0, 0.2)))
        tex.append((tx - tx.min()) / (tx.max() - tx.min()))
    K = np.array([[280.0, 0, W / 2], [0, 280.0, H / 2], [0, 0, 1]])
    Rs, ts, ims = [], [], []
    for k in range(n):
        a = np.deg2rad(20 + 50 * k / (n - 1))
        eye = np.array([5.5 * np.cos(a), 3.5 + 0.3 * np.sin(3 * k), 5.5 * np.sin(a)])
        R, t = _look_at(eye, (1.2, 1.0, 1.2))
        Rs.append(R)
        ts.append(t)
        ims.append(_render(R, t, K, H, W, tex))
    return np.stack(Rs), np.stack(ts), K, ims


def test_colmap_reconstructs_rendered_scene(tmp_path):
    R_gt, t_gt, _K, ims = _scene()
    paths = []
    for k, im in enumerate(ims):
        p = tmp_path / f"view_{k}.png"
        cv2.imwrite(str(p), im)
        paths.append(str(p))
    pred = ColmapPredictor()
    item = {"paths": paths, "R_cam_from_world": torch.tensor(R_gt, dtype=torch.float32),
            "t_cam_from_world": torch.tensor(t_gt, dtype=torch.float32)}
    out = pred.predict(item, 2, torch.Generator().manual_seed(0))
    assert out.R_cam_from_world.shape == (2, 8, 3, 3)
    assert torch.equal(out.R_cam_from_world[0], out.R_cam_from_world[1])
    assert out.extra["image_source"] == "paths"
    assert int(out.valid[0].sum()) >= 7
    rot, trans = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0],
                                 torch.tensor(R_gt), torch.tensor(t_gt), valid=out.valid[0])
    assert accuracy(rot, 15) > 80.0
    assert accuracy(trans, 15) > 80.0
    assert float(np.median(rot)) < 2.0


def test_colmap_no_model_marks_all_invalid():
    flat = [np.full((60, 80, 3), 128, np.uint8) for _ in range(3)]
    with pytest.warns(RuntimeWarning, match="no model"):
        res = run_colmap(flat)
    assert res.num_registered == 0 and not res.valid.any()
    assert res.R_cam_from_world.shape == (3, 3, 3)
    assert np.allclose(res.R_cam_from_world, np.eye(3))


def test_colmap_bad_inputs(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.png"):
        run_colmap([tmp_path / "missing.png"])
    with pytest.raises(FileNotFoundError, match="not found"):
        ColmapPredictor(root=tmp_path / "nope")
    with pytest.raises(ValueError, match="frame key"):
        resolve_frame_paths(tmp_path, ["no_slashes"])
    (tmp_path / "cat" / "seq" / "images").mkdir(parents=True)
    (tmp_path / "cat" / "seq" / "images" / "frame000007.jpg").write_bytes(b"")
    assert resolve_frame_paths(tmp_path, ["cat/seq/7"])[0].name == "frame000007.jpg"
    with pytest.raises(FileNotFoundError, match="cat/seq/8"):
        resolve_frame_paths(tmp_path, ["cat/seq/8"])
