"""quacamfm.geometry.alignment: Umeyama similarity, against known transforms and scipy's Kabsch."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.geometry.alignment import rotation_angle_deg, umeyama


def test_umeyama_recovers_known_similarity():
    rng = np.random.default_rng(6)
    src = torch.tensor(rng.normal(size=(12, 3)))
    R_true = torch.tensor(Rotation.from_rotvec([0.4, 2.5, -0.7]).as_matrix())
    s_true, t_true = 2.5, torch.tensor([1.0, -4.0, 0.5], dtype=torch.float64)
    dst = s_true * src @ R_true.T + t_true
    s, R, t = umeyama(src, dst)
    assert s.item() == pytest.approx(s_true)
    assert torch.allclose(R, R_true, atol=1e-10) and torch.allclose(t, t_true, atol=1e-10)
    s1, _, _ = umeyama(src, dst, with_scale=False)
    assert s1.item() == 1.0


def test_umeyama_reflection_guard():
    rng = np.random.default_rng(7)
    src = torch.tensor(rng.normal(size=(20, 3)) * [3.0, 2.0, 0.5])
    mirror = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))
    dst = src @ mirror  # a reflection: no rotation reproduces it
    s, R, t = umeyama(src, dst, with_scale=False)
    assert torch.det(R).item() == pytest.approx(1.0)
    # the unguarded Procrustes solution is the mirror itself (det -1)
    xs, xd = src - src.mean(0), dst - dst.mean(0)
    U, _, Vh = torch.linalg.svd(xd.T @ xs)
    assert torch.det(U @ Vh).item() == pytest.approx(-1.0)
    # independent reference for the best proper rotation: scipy's Kabsch
    R_ref, _ = Rotation.align_vectors(xd.numpy(), xs.numpy())
    assert np.allclose(R.numpy(), R_ref.as_matrix(), atol=1e-8)


def test_rotation_angle_deg_matches_rotvec_norm_batched_and_at_the_ends():
    rng = np.random.default_rng(8)
    axes = rng.normal(size=(5, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.0, 1e-3, 37.0, 120.0, 180.0])
    R = Rotation.from_rotvec(axes * np.radians(angles)[:, None]).as_matrix()
    got = rotation_angle_deg(R)
    assert got.shape == (5,)
    # near 0 arccos loses precision (1e-3 deg is ~1.5e-10 in the cosine): a loose tolerance there
    assert np.allclose(got, angles, atol=1e-3)
    # the relative angle of two rotations, and a rounding overshoot of the cosine is clipped
    A, B = R[2], R[3]
    assert rotation_angle_deg(A @ B.T) == pytest.approx(
        np.degrees(np.linalg.norm(Rotation.from_matrix(A @ B.T).as_rotvec())))
    assert rotation_angle_deg(np.eye(3) * (1.0 + 1e-12)) == 0.0
