"""quacamfm.sfm on a small rendered scene with known cameras: recovery, provenance of a camera
without matches, the two-view path, self-calibration, alignment, the temporary workspace."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation
from sfm_scene import arc_cameras, render_views

from quacamfm.geometry.alignment import align_poses, apply_similarity, rotation_mean, umeyama
from quacamfm.matching import build_matcher
from quacamfm.sfm import Provenance, SfmOptions, reconstruct
from quacamfm.sfm.calibration import estimate_focal_ratio, estimate_focal_ratio_cycles
from quacamfm.sfm.placement import place_two_view
from quacamfm.sfm.verify import PairGeometry, refit_uncalibrated

pytest.importorskip("pycolmap")
HW = (240, 320)
CENTRE = np.array([160.0, 120.0])


@pytest.fixture(scope="module")
def scene():
    torch.set_num_threads(1)
    return render_views(5, hw=HW, span_deg=40.0)


def _angle(M: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1))))


def _pair_errors(R_p, t_p, R, t, idx):
    """Max relative-rotation error and max translation-direction error (deg) over pairs."""
    rot, tra = [], []
    for a in idx:
        for b in idx:
            if a >= b:
                continue
            Rr_p, Rr = R_p[b] @ R_p[a].T, R[b] @ R[a].T
            rot.append(_angle(Rr_p.T @ Rr))
            d_p = t_p[b] - Rr_p @ t_p[a]
            d = t[b] - Rr @ t[a]
            c = abs(d_p @ d) / (np.linalg.norm(d_p) * np.linalg.norm(d))
            tra.append(float(np.degrees(np.arccos(np.clip(c, 0, 1)))))
    return max(rot), max(tra)


def _gt_intrinsics(n, f):
    return np.full((n, 2), f), np.tile(CENTRE, (n, 1))


def test_recovers_known_cameras_with_given_intrinsics(scene):
    images, _, R, t, f = scene
    res = reconstruct(images, "sift", intrinsics=_gt_intrinsics(5, f))
    assert res.provenance == [Provenance.GEOMETRY] * 5 and res.valid.all()
    assert res.intrinsics_source == ["given"] * 5
    assert np.allclose(res.focal_px, f) and np.allclose(res.principal_px, CENTRE)  # kept fixed
    rot, tra = _pair_errors(res.R_cam_from_world, res.t_cam_from_world, R, t, range(5))
    assert rot < 1.0 and tra < 3.0
    assert (res.num_points > 50).all() and np.nanmax(res.reproj_error_px) < 2.0
    assert (res.num_inliers > 0).all()


def test_recovers_known_cameras_with_estimated_focal(scene):
    images, _, R, t, f = scene
    res = reconstruct(images, "sift")
    assert res.provenance == [Provenance.GEOMETRY] * 5
    assert all(s.endswith("+ba") for s in res.intrinsics_source)
    assert abs(res.focal_px[0, 0] / f - 1) < 0.05  # the guess was 1.2 * 320 = 384
    rot, _ = _pair_errors(res.R_cam_from_world, res.t_cam_from_world, R, t, range(5))
    assert rot < 2.0


def _similar_prior(R, t, rng):
    """The true poses in another world frame (rotation, scale 3, offset) with small noise."""
    Q = Rotation.random(random_state=1).as_matrix()
    R_pr = np.stack([Rk @ Q.T for Rk in R])
    C = -np.einsum("nji,nj->ni", R, t)
    C_pr = 3.0 * C @ Q.T + np.array([1.0, -2.0, 0.5])
    R_pr = np.stack([Rotation.from_rotvec(0.01 * rng.standard_normal(3)).as_matrix() @ Rk
                     for Rk in R_pr])
    return R_pr, -np.einsum("nij,nj->ni", R_pr, C_pr)


def test_camera_without_matches_is_placed_by_the_prior(scene):
    images, _, R, t, f = scene
    rng = np.random.default_rng(0)
    noise = np.full((*HW, 3), 128, np.uint8)  # a blank photo: no features at all
    imgs = [*images, noise]
    R_all = np.concatenate([R, R[2:3]])  # its true pose: say camera 2's, moved back
    t_all = np.concatenate([t, t[2:3] + np.array([[0.0, 0.0, 1.0]])])
    prior = _similar_prior(R_all, t_all, rng)
    res = reconstruct(imgs, "sift", intrinsics=_gt_intrinsics(6, f), prior=prior)
    assert res.provenance[:5] == [Provenance.GEOMETRY] * 5
    assert res.provenance[5] == Provenance.FLOW and res.valid.all()
    assert res.num_inliers[5] == 0 and res.num_points[5] == 0
    rot, tra = _pair_errors(res.R_cam_from_world, res.t_cam_from_world, R_all, t_all, range(6))
    assert rot < 3.0 and tra < 5.0  # the aligned prior pose is right, in the right frame
    # without a prior the camera has no pose
    res2 = reconstruct(imgs, "sift", intrinsics=_gt_intrinsics(6, f))
    assert res2.provenance[5] == Provenance.NONE and not res2.valid[5]
    assert res2.valid[:5].all()
    assert res2.counts() == {"geometry": 5, "two-view": 0, "flow": 0, "none": 1}


def test_two_views(scene):
    images, _, R, t, f = scene
    res = reconstruct(images[1:3], "sift", intrinsics=_gt_intrinsics(2, f))
    assert res.valid.all()
    assert set(res.provenance) <= {Provenance.GEOMETRY, Provenance.TWO_VIEW}
    rot, tra = _pair_errors(res.R_cam_from_world, res.t_cam_from_world, R[1:3], t[1:3], [0, 1])
    assert rot < 1.0 and tra < 3.0


def test_place_two_view_from_exact_pairs():
    R, t = arc_cameras(4, 60.0)
    pairs = []
    for i in range(4):
        for j in range(i + 1, 4):
            Rji = R[j] @ R[i].T
            tji = t[j] - Rji @ t[i]
            pairs.append(PairGeometry(i, j, "CALIBRATED", 200, None, Rji,
                                      tji / np.linalg.norm(tji), 5.0))
    R_out, t_out = np.tile(np.eye(3), (4, 1, 1)), np.zeros((4, 3))
    posed = np.zeros(4, bool)
    new = place_two_view(R_out, t_out, posed, pairs, None)
    assert new.all() and posed.all()
    rot, tra = _pair_errors(R_out, t_out, R, t, range(4))
    assert rot < 1e-6 and tra < 1e-4  # rays intersect exactly
    # a pair below the inlier threshold is not used
    weak = [PairGeometry(0, 1, "CALIBRATED", 20, None, pairs[0].R_j_from_i,
                         pairs[0].t_j_from_i, 5.0)]
    posed = np.zeros(2, bool)
    assert not place_two_view(np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)), posed, weak,
                              None).any()


def _projected_views(n: int = 4, f_true: float = 0.8 * 640, seed: int = 0, yaw: float = 0.25):
    """Noisy projections (0.5 px) of one point cloud into ``n`` 640 x 480 views; returns the
    views and their true ``R_cam_from_world``, ``t_cam_from_world``."""
    rng = np.random.default_rng(seed)
    X = rng.uniform([-3, -2, 2], [3, 2, 8], (300, 3))  # depth varies, fills the view
    Rs = [Rotation.from_rotvec([0.0, yaw * (k - 1.5), 0.05 * k]).as_matrix() for k in range(n)]
    Cs = [np.array([1.2 * (k - 1.5), 0.2 * k, 0.0]) for k in range(n)]

    def project(R, C):
        x = (X - C) @ R.T
        uv = f_true * x[:, :2] / x[:, 2:] + np.array([320.0, 240.0])
        return uv + 0.5 * rng.standard_normal(uv.shape)

    views = [project(R, C) for R, C in zip(Rs, Cs, strict=True)]
    return views, np.stack(Rs), np.stack([-R @ C for R, C in zip(Rs, Cs, strict=True)])


def test_self_calibration_recovers_the_focal():
    rng = np.random.default_rng(0)
    hw = np.array([[480.0, 640.0]] * 4)
    views, _, _ = _projected_views()
    pts = [(i, j, views[i], views[j]) for i in range(4) for j in range(i + 1, 4)]
    est = estimate_focal_ratio(pts, hw)
    assert est.phi is not None and abs(est.phi / 0.8 - 1) < 0.1  # within one grid step
    # random "matches": no focal explains them, the guess is kept
    noise = [(i, j, rng.uniform(0, 640, (100, 2)), rng.uniform(0, 640, (100, 2)))
             for i, j, _, _ in pts[:3]]
    assert estimate_focal_ratio(noise, hw).phi is None
    assert estimate_focal_ratio([], hw).phi is None


def test_cycle_self_calibration_recovers_the_focal():
    hw = np.array([[480.0, 640.0]] * 3)
    views, _, _ = _projected_views(3, f_true=0.7 * 640, seed=1, yaw=0.7)
    pts = [(i, j, views[i], views[j]) for i in range(3) for j in range(i + 1, 3)]
    est = estimate_focal_ratio_cycles(pts, hw)
    assert est.num_triplets == 1 and len(est.cycle_deg) == 15
    assert est.method == "cycles" and abs(est.phi / 0.7 - 1) < 0.1  # within one grid step
    assert min(est.cycle_deg) < 2.0  # the true focal closes the cycle
    # a pair given the other way round is the same triplet
    flipped = [(j, i, b, a) if (i, j) == (0, 2) else (i, j, a, b) for i, j, a, b in pts]
    assert abs(estimate_focal_ratio_cycles(flipped, hw).phi - est.phi) < 1e-9
    # no triplet (two pairs only) or random matches: the guess is kept
    none = estimate_focal_ratio_cycles(pts[:2], hw)
    assert none.phi is None and none.num_triplets == 0
    rng = np.random.default_rng(2)
    noise = [(i, j, rng.uniform(0, 640, (100, 2)), rng.uniform(0, 640, (100, 2)))
             for i, j, _, _ in pts]
    assert estimate_focal_ratio_cycles(noise, hw).phi is None


class _Cams:
    """The part of a Workspace that :func:`refit_uncalibrated` reads: ``camera(k)``."""

    def __init__(self, f: float) -> None:
        import pycolmap

        self.cam = pycolmap.Camera.create_from_model_name(1, "SIMPLE_PINHOLE", f, 640, 480)
        self.cam.params = np.array([f, 320.0, 240.0])

    def camera(self, k: int):
        return self.cam


def test_refit_uncalibrated_poses_with_trusted_intrinsics():
    from quacamfm.matching import Features

    f = 0.8 * 640
    views, R, t = _projected_views(2, f_true=f, seed=3)
    feats = [Features(v, np.zeros((len(v), 8), np.float32), np.ones(len(v)), (480, 640))
             for v in views]
    inl = np.stack([np.arange(300), np.arange(300)], axis=1)
    wrong = Rotation.from_rotvec([0.0, 0.5, 0.0]).as_matrix()

    def pair(config):
        return PairGeometry(0, 1, config, 300, None, wrong, np.array([1.0, 0, 0]), 5.0, inl)

    pairs = [pair("UNCALIBRATED"), pair("CALIBRATED")]
    assert refit_uncalibrated(_Cams(f), pairs, feats, [True, True]) == 1
    R_true = R[1] @ R[0].T
    assert _angle(pairs[0].R_j_from_i.T @ R_true) < 0.5  # re-estimated with the intrinsics
    t_true = (t[1] - R_true @ t[0]) / np.linalg.norm(t[1] - R_true @ t[0])
    assert pairs[0].t_j_from_i @ t_true > 0.999
    assert pairs[1].R_j_from_i is wrong  # only UNCALIBRATED pairs are touched
    untrusted = [pair("UNCALIBRATED")]
    assert refit_uncalibrated(_Cams(f), untrusted, feats, [True, False]) == 0
    assert untrusted[0].R_j_from_i is wrong  # a guessed focal: COLMAP's pose is kept


def test_alignment_helpers():
    rng = np.random.default_rng(3)
    Q = Rotation.random(random_state=2).as_matrix()
    R = Rotation.random(5, random_state=4).as_matrix()
    t = rng.standard_normal((5, 3))
    # destination = source seen from a world scaled by 2.5, rotated by Q, shifted
    R_dst = R @ Q.T
    C = -np.einsum("nji,nj->ni", R, t)
    C_dst = 2.5 * C @ Q.T + np.array([0.3, 0.1, -1.0])
    t_dst = -np.einsum("nij,nj->ni", R_dst, C_dst)
    sim = align_poses(R, t, R_dst, t_dst)
    assert sim.s == pytest.approx(2.5) and np.allclose(sim.Q, Q)
    R2, t2 = apply_similarity(sim, R, t)
    assert np.allclose(R2, R_dst) and np.allclose(t2, t_dst)
    one = align_poses(R[:1], t[:1], R_dst[:1], t_dst[:1])  # one camera: rotation, s = 1
    assert np.allclose(one.Q, Q) and one.s == 1.0
    s, Rm, d = umeyama(torch.as_tensor(C), torch.as_tensor(C_dst))
    assert float(s) == pytest.approx(2.5) and np.allclose(Rm.numpy(), Q)
    assert np.allclose(rotation_mean(np.stack([Q, Q, Q])), Q)


def test_workspace_is_removed_and_inputs_untouched(scene, tmp_path, monkeypatch):
    images, _, _, _, f = scene
    photos = tmp_path / "photos"
    photos.mkdir()
    paths = []
    for k, im in enumerate(images[:3]):
        paths.append(photos / f"p{k}.png")
        Image.fromarray(im).save(paths[-1])
    before = {p.name: p.read_bytes() for p in photos.iterdir()}
    work = tmp_path / "tmp"
    work.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(work))
    res = reconstruct(paths, "sift", intrinsics=_gt_intrinsics(3, f))
    assert res.valid.all()
    assert {p.name: p.read_bytes() for p in photos.iterdir()} == before
    assert list(work.iterdir()) == []
    sift = build_matcher("sift")
    feats = sift.extract_all(paths)
    bad = [feats[0], feats[1], sift.extract(images[0][:100])]  # wrong size for image 2
    with pytest.raises(ValueError, match="image 2"):
        reconstruct(paths, features=bad, matches={})
    assert list(work.iterdir()) == []
    with pytest.raises(ValueError, match="prior"):
        reconstruct(paths, "sift", prior=(np.zeros((2, 3, 3)), np.zeros((2, 3))))
    with pytest.raises(FileNotFoundError, match="missing.jpg"):
        reconstruct([paths[0], Path(photos / "missing.jpg")], "sift")
    with pytest.raises(ValueError, match="mapper"):
        SfmOptions(mapper="nope")
