"""Geometric guidance: Sampson error, zero-match fallback, improvement on a toy two-view problem."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.flow import PosePrior, integrate
from quacamfm.geometry.epipolar import MatchSet, intrinsics_matrices, sampson_errors
from quacamfm.geometry.quaternion import quat_inv, quat_log, quat_mul, rotmat_to_quat
from quacamfm.inference.guidance import EpipolarGuidance, GuidanceConfig, robust_sampson_loss
from quacamfm.matching.opencv_sift import sift_matches

_NEEDS_CV2 = "needs the guidance extra (OpenCV): pip install 'quacamfm[guidance]'"


def guided_integrate(vel, q0, tau0, K, ms, cfg, steps):
    """The guided flow as the sampler runs it: the field wrapped, then integrated."""
    guide = EpipolarGuidance(K, ms, cfg, steps=steps)
    return integrate(guide(vel), q0, tau0, steps=steps), guide.info

def _two_view(rng, n_pts=60, rot_deg=20.0, noise_px=0.0):
    R0 = np.eye(3)
    R1 = Rotation.from_rotvec(np.deg2rad(rot_deg) * np.array([0.2, 1.0, 0.1]) / np.sqrt(1.05))
    R1 = R1.as_matrix()
    t0 = np.zeros(3)
    t1 = np.array([-0.8, 0.05, 0.1])
    X = rng.uniform([-1, -1, 3], [1, 1, 5], size=(n_pts, 3))
    K = np.array([[200.0, 0, 80], [0, 210.0, 75], [0, 0, 1]])

    def proj(R, t):
        x = (X @ R.T + t) @ K.T
        return x[:, :2] / x[:, 2:] + rng.normal(0, noise_px, size=(n_pts, 2))

    R = np.stack([R0, R1])
    t = np.stack([t0, t1])
    return R, t, K, proj(R0, t0), proj(R1, t1)


def _matchset(x0, x1, n=2):
    return MatchSet.from_lists({(0, 1): (x0, x1)}, n, min_matches=8)


def test_sampson_zero_for_true_pose_and_matches_hand_formula():
    rng = np.random.default_rng(0)
    R, t, K, x0, x1 = _two_view(rng)
    Kt = intrinsics_matrices([[200.0, 210.0]] * 2, [[80.0, 75.0]] * 2)
    assert np.allclose(Kt[0].numpy(), K)
    ms = _matchset(x0, x1)
    e = sampson_errors(torch.tensor(R)[None], torch.tensor(t)[None], Kt, ms)
    assert e.shape == (1, 1, 60)
    assert float(e.max()) < 1e-12
    # a wrong pose: compare with an independent numpy Sampson computation
    Rw = Rotation.from_rotvec([0.0, 0.1, 0.0]).as_matrix() @ R[1]
    Rs = np.stack([R[0], Rw])
    e = sampson_errors(torch.tensor(Rs)[None], torch.tensor(t)[None], Kt, ms)[0, 0].numpy()
    tx = t[1] / np.linalg.norm(t[1])
    E = np.array([[0, -tx[2], tx[1]], [tx[2], 0, -tx[0]], [-tx[1], tx[0], 0]]) @ Rw
    F = np.linalg.inv(K).T @ E @ np.linalg.inv(K)
    ref = []
    for a, b in zip(x0, x1):
        a3, b3 = np.append(a, 1), np.append(b, 1)
        Fa, Fb = F @ a3, F.T @ b3
        ref.append((b3 @ F @ a3) ** 2 / (Fa[0] ** 2 + Fa[1] ** 2 + Fb[0] ** 2 + Fb[1] ** 2))
    assert np.allclose(e, ref, rtol=1e-9, atol=1e-12)
    assert e.mean() > 1.0


def _wrong_target_field(R_target, t_target):
    q_target = rotmat_to_quat(torch.tensor(R_target))[None]
    tau_target = torch.tensor(t_target)[None]

    def vel(q, tau, t):
        rem = max(1.0 - t, 1e-6)
        omega = quat_log(quat_mul(quat_inv(q), q_target.expand_as(q))) / rem
        return omega, (tau_target - tau) / rem

    return vel


def test_guidance_improves_epipolar_error_on_toy_two_view():
    rng = np.random.default_rng(1)
    R, t, K, x0, x1 = _two_view(rng, noise_px=0.3)
    Kt = torch.tensor(np.stack([K, K]))
    ms = _matchset(x0, x1)
    # the "network" flows to a wrong endpoint: camera 1 off by 6 degrees
    R_bad = R.copy()
    R_bad[1] = Rotation.from_rotvec(np.deg2rad(6.0) * np.array([1.0, 0, 0])).as_matrix() @ R[1]
    vel = _wrong_target_field(R_bad, t)
    g = torch.Generator().manual_seed(0)
    q0, tau0 = PosePrior().sample((3, 2), g, dtype=torch.float64)
    plain = integrate(vel, q0, tau0, steps=30)
    cfg = GuidanceConfig(last_steps=10, iters=3, strength=1.0)
    res, info = guided_integrate(vel, q0, tau0, Kt, ms, cfg, steps=30)
    assert info["guided"] and info["guided_evals"] == 10
    from quacamfm.geometry.quaternion import quat_to_rotmat

    def err(r):
        Rq = quat_to_rotmat(r.q)
        return robust_sampson_loss(Rq, r.tau, Kt, ms)

    e_plain, e_guided = err(plain), err(res)
    assert torch.all(e_guided < 0.5 * e_plain), (e_plain, e_guided)
    # the relative rotation moved toward the truth
    def rel_err(r):
        Rq = quat_to_rotmat(r.q).numpy()
        rel = Rq[:, 1] @ np.swapaxes(Rq[:, 0], -1, -2)
        true_rel = R[1] @ R[0].T
        return np.array([Rotation.from_matrix(true_rel.T @ m).magnitude() for m in rel])

    assert np.all(rel_err(res) < rel_err(plain))
    # still unit quaternions
    assert torch.allclose(res.q.norm(dim=-1), torch.ones(3, 2, dtype=torch.float64))


def test_zero_matches_falls_back_to_unguided():
    pytest.importorskip("cv2", reason=_NEEDS_CV2)
    flat = torch.full((3, 3, 64, 64), 0.5)
    ms = sift_matches(flat)
    assert ms.num_pairs == 0 and ms.num_frames == 3
    rng = np.random.default_rng(2)
    R, t, _, _, _ = _two_view(rng)
    R3 = np.concatenate([R, R[1:]]).copy()
    t3 = np.concatenate([t, t[1:]]).copy()
    vel = _wrong_target_field(R3, t3)
    g = torch.Generator().manual_seed(3)
    q0, tau0 = PosePrior().sample((2, 3), g, dtype=torch.float64)
    K = intrinsics_matrices([[50.0, 50.0]] * 3, [[32.0, 32.0]] * 3)
    with pytest.warns(RuntimeWarning, match="no image pair"):
        res, info = guided_integrate(vel, q0, tau0, K, ms, GuidanceConfig(), steps=12)
    plain = integrate(vel, q0, tau0, steps=12)
    assert not info["guided"]
    assert torch.equal(res.q, plain.q) and torch.equal(res.tau, plain.tau)
    # loss with no pairs is zero, not NaN
    assert torch.equal(robust_sampson_loss(torch.eye(3).expand(1, 3, 3, 3), torch.zeros(1, 3, 3),
                                           K, ms), torch.zeros(1))


def test_too_few_matches_pair_is_dropped_and_bad_input_rejected():
    a = np.zeros((5, 2))
    ms = MatchSet.from_lists({(0, 1): (a, a), (1, 2): (np.ones((9, 2)), np.ones((9, 2)))}, 3,
                             min_matches=8)
    assert ms.num_pairs == 1 and ms.pairs.tolist() == [[1, 2]]
    with pytest.raises(ValueError, match="pair"):
        MatchSet.from_lists({(0, 3): (a, a)}, 3)
    with pytest.raises(ValueError, match="last_steps"):
        GuidanceConfig(last_steps=-1)
    with pytest.raises(ValueError, match="focal_px"):
        intrinsics_matrices([[0.0, 1.0]], [[1.0, 1.0]])


def test_sift_matches_on_shifted_texture():
    rng = np.random.default_rng(4)
    cv2 = pytest.importorskip("cv2", reason=_NEEDS_CV2)

    tex = cv2.GaussianBlur(rng.uniform(0, 1, (200, 200)).astype(np.float32), (0, 0), 1.5)
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    a, b = tex[20:148, 20:148], tex[26:154, 17:145]  # b(x) = a(x + (-3, 6))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ms = sift_matches([a, b], GuidanceConfig(ransac=False).sift())
    assert ms.num_pairs == 1
    d = (ms.x_j - ms.x_i)[0][ms.mask[0]]
    med = d.median(dim=0).values
    assert torch.allclose(med, torch.tensor([3.0, -6.0], dtype=torch.float64), atol=0.3)
