"""Quaternion algebra against scipy.spatial.transform (an independent implementation)."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from quacamfm.geometry import quaternion as Q


def _rand_quats(n, seed, dtype=torch.float64):
    return torch.from_numpy(Rotation.random(n, random_state=seed).as_quat()).to(dtype)  # xyzw


def test_product_matches_scipy():
    p, q = _rand_quats(200, 0), _rand_quats(200, 1)
    ours = Q.quat_mul(p, q).numpy()
    ref = (Rotation.from_quat(p.numpy()) * Rotation.from_quat(q.numpy())).as_quat()
    # same rotation up to sign
    dots = np.abs((ours * ref).sum(-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    # and the matrix of the product is the product of the matrices
    np.testing.assert_allclose(
        Q.quat_to_rotmat(Q.quat_mul(p, q)).numpy(),
        Rotation.from_quat(p.numpy()).as_matrix() @ Rotation.from_quat(q.numpy()).as_matrix(),
        atol=1e-12,
    )


def test_hamilton_product_by_hand():
    # i * j = k in XYZW order
    i = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64)
    j = torch.tensor([0, 1.0, 0, 0], dtype=torch.float64)
    k = torch.tensor([0, 0, 1.0, 0], dtype=torch.float64)
    assert torch.equal(Q.quat_mul(i, j), k)
    assert torch.equal(Q.quat_mul(j, i), -k)


def test_exp_log_match_scipy_rotvec():
    v = torch.from_numpy(np.random.default_rng(0).normal(size=(500, 3)))
    q = Q.quat_exp(v)
    ref = Rotation.from_rotvec(v.numpy()).as_quat()
    np.testing.assert_allclose(np.abs((q.numpy() * ref).sum(-1)), 1.0, atol=1e-12)
    lv = Q.quat_log(q).numpy()
    np.testing.assert_allclose(lv, Rotation.from_quat(q.numpy()).as_rotvec(), atol=1e-10)
    assert np.all(np.linalg.norm(lv, axis=-1) <= math.pi + 1e-12)


def test_exp_is_full_angle_not_half():
    # Exp of a rotation vector of angle a about z must rotate x by a, not a/2
    a = 0.7
    q = Q.quat_exp(torch.tensor([0, 0, a], dtype=torch.float64))
    x = Q.quat_rotate(q, torch.tensor([1.0, 0, 0], dtype=torch.float64))
    assert torch.allclose(x, torch.tensor([math.cos(a), math.sin(a), 0], dtype=torch.float64))


def test_slerp_matches_scipy():
    q0, q1 = _rand_quats(100, 2), _rand_quats(100, 3)
    for t in (0.0, 0.25, 0.5, 0.9, 1.0):
        ours = Q.quat_slerp(q0, q1, t).numpy()
        for i in range(0, 100, 9):
            ref = Slerp([0, 1], Rotation.from_quat(np.stack([q0[i].numpy(), q1[i].numpy()])))(t)
            assert abs(abs(np.dot(ours[i], ref.as_quat())) - 1) < 1e-10


def test_slerp_endpoints_exact():
    q0, q1 = _rand_quats(100, 4), _rand_quats(100, 5)
    assert torch.allclose(Q.quat_slerp(q0, q1, 0.0), q0, atol=1e-15)
    d = (Q.quat_slerp(q0, q1, 1.0) * q1).sum(-1).abs()
    assert torch.allclose(d, torch.ones_like(d), atol=1e-12)


def test_geodesic_sign_invariant_and_matches_scipy():
    q0, q1 = _rand_quats(300, 6), _rand_quats(300, 7)
    d = Q.quat_geodesic(q0, q1)
    ref = (Rotation.from_quat(q0.numpy()).inv() * Rotation.from_quat(q1.numpy())).magnitude()
    np.testing.assert_allclose(d.numpy(), ref, atol=1e-10)
    assert torch.allclose(Q.quat_geodesic(-q0, q1), d)
    assert torch.allclose(Q.quat_geodesic(q0, -q1), d)


def test_order_converters():
    q = _rand_quats(10, 8)
    wxyz = Q.xyzw_to_wxyz(q)
    np.testing.assert_allclose(
        wxyz.numpy(), Rotation.from_quat(q.numpy()).as_quat(scalar_first=True), atol=0
    )
    assert torch.equal(Q.wxyz_to_xyzw(wxyz), q)


def test_rotmat_roundtrip_matches_scipy():
    q = _rand_quats(100, 9)
    R = Q.quat_to_rotmat(q)
    np.testing.assert_allclose(R.numpy(), Rotation.from_quat(q.numpy()).as_matrix(), atol=1e-12)
    q2 = Q.rotmat_to_quat(R)
    assert torch.all(q2[..., 3] >= 0)
    assert torch.allclose((q2 * q).sum(-1).abs(), torch.ones(100, dtype=torch.float64), atol=1e-12)


@pytest.mark.parametrize(
    "rotvec",
    [
        [0.0, 0.0, 0.0],  # identity
        [1e-7, 0.0, 0.0],  # tiny angle
        [0.0, -1e-7, 1e-7],
        [math.pi, 0.0, 0.0],  # angle pi
        [0.0, 0.0, math.pi - 1e-7],
    ],
)
def test_edge_cases_values_and_gradients(rotvec):
    v = torch.tensor(rotvec, dtype=torch.float64, requires_grad=True)
    q = Q.quat_exp(v)
    ref = Rotation.from_rotvec(np.array(rotvec)).as_quat()
    assert abs(abs(float((q.detach().numpy() * ref).sum())) - 1) < 1e-12
    (q * torch.tensor([0.3, -0.2, 0.5, 0.7], dtype=torch.float64)).sum().backward()
    assert torch.isfinite(v.grad).all()
    # Log at the same point, and its gradient
    qq = q.detach().clone().requires_grad_(True)
    w = Q.quat_log(qq)
    np.testing.assert_allclose(
        np.linalg.norm(w.detach().numpy()), np.linalg.norm(rotvec), atol=1e-9
    )
    w.sum().backward()
    assert torch.isfinite(qq.grad).all()


def test_antipodal_pair_geodesic_zero_and_slerp_constant():
    q = _rand_quats(5, 10)
    assert torch.allclose(Q.quat_geodesic(q, -q), torch.zeros(5, dtype=torch.float64), atol=1e-7)
    mid = Q.quat_slerp(q, -q, 0.5)  # shortest arc between q and -q is no motion
    assert torch.allclose(Q.quat_geodesic(mid, q), torch.zeros(5, dtype=torch.float64), atol=1e-7)


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="unit"):
        Q.check_unit_quat(torch.tensor([1.0, 1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="NaN"):
        Q.check_unit_quat(torch.tensor([float("nan"), 0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="not a rotation"):
        Q.rotmat_to_quat(torch.diag(torch.tensor([1.0, 1.0, -1.0])))
    with pytest.raises(ValueError, match="not a rotation"):
        Q.rotmat_to_quat(2 * torch.eye(3))
    with pytest.raises(ValueError, match="broadcast"):
        Q.quat_mul(torch.zeros(3, 4), torch.zeros(2, 4))
    with pytest.raises(ValueError, match=r"\(\.\.\., 4\)"):
        Q.quat_mul(torch.zeros(3, 3), torch.zeros(3, 4))


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_property_log_of_relative_rotation(a, b):
    qa = Q.quat_exp(torch.tensor(a, dtype=torch.float64))
    qb = Q.quat_exp(torch.tensor(b, dtype=torch.float64))
    w = Q.quat_log(Q.quat_mul(Q.quat_inv(qa), qb))
    assert w.norm() <= math.pi + 1e-9
    ra, rb = Rotation.from_rotvec(a), Rotation.from_rotvec(b)
    assert abs(w.norm().item() - (ra.inv() * rb).magnitude()) < 1e-8
