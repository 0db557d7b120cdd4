"""Camera conventions: round trips and projections, each convention's projection written by hand."""

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quacamfm.geometry.cameras import (
    Cameras,
    camera_centres,
    opencv_to_pytorch3d,
    pytorch3d_to_opencv,
)
from quacamfm.geometry.canonical import canonicalize, optical_axes_intersection, to_reference_frame


def _look_at_cams(n, seed):
    """Cameras on a sphere looking at the origin, built by hand in OpenCV axes."""
    rng = np.random.default_rng(seed)
    Rs, ts = [], []
    for _ in range(n):
        c = rng.normal(size=3)
        c = c / np.linalg.norm(c) * rng.uniform(2, 4)
        z = -c / np.linalg.norm(c)
        up = np.array([0.0, -1.0, 0.0])
        x = np.cross(up, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])  # rows: camera axes in world -> R_cam_from_world
        Rs.append(R)
        ts.append(-R @ c)
    H, W = 120.0, 160.0
    return Cameras(
        torch.tensor(np.array(Rs)),
        torch.tensor(np.array(ts)),
        torch.tensor([[150.0, 155.0]] * n, dtype=torch.float64),
        torch.tensor([[82.0, 58.5]] * n, dtype=torch.float64),
        torch.tensor([[H, W]] * n, dtype=torch.float64),
    )


def _proj_opencv(R, t, f, p, X):
    x = R @ X + t
    return f * x[:2] / x[2] + p


def _proj_p3d(R, T, f_ndc, p_ndc, hw, X):
    """PyTorch3D: row vectors, +X left, +Y up; NDC isotropic; pixel = centre - s * ndc."""
    H, W = hw
    s = min(H, W) / 2
    Xc = X @ R + T
    ndc = f_ndc * Xc[:2] / Xc[2] + p_ndc
    return np.array([W / 2 - s * ndc[0], H / 2 - s * ndc[1]])


def _proj_opengl(c2w, f, p, X):
    """OpenGL: camera looks down -Z, +Y up; image v grows downwards."""
    w2c = np.linalg.inv(c2w)
    x = w2c[:3, :3] @ X + w2c[:3, 3]
    depth = -x[2]
    return np.array([p[0] + f[0] * x[0] / depth, p[1] - f[1] * x[1] / depth])


def _to_all(c: Cameras):
    p3d = c.to_pytorch3d()
    return {
        "opencv": c,
        "pytorch3d": Cameras.from_pytorch3d(
            p3d["R"], p3d["T"], p3d["focal_ndc"], p3d["principal_ndc"], p3d["image_hw"]
        ),
        "opengl": Cameras.from_opengl_c2w(
            c.to_opengl_c2w(), c.focal_px, c.principal_px, c.image_hw
        ),
    }


def test_point_projects_to_same_pixel_in_every_convention():
    cams = _look_at_cams(6, 0)
    X = np.array([0.1, -0.2, 0.05])
    p3d = cams.to_pytorch3d()
    gl = cams.to_opengl_c2w().numpy()
    for i in range(6):
        uv_cv = _proj_opencv(
            cams.R_cam_from_world[i].numpy(),
            cams.t_cam_from_world[i].numpy(),
            cams.focal_px[i].numpy(),
            cams.principal_px[i].numpy(),
            X,
        )
        uv_p3d = _proj_p3d(
            p3d["R"][i].numpy(),
            p3d["T"][i].numpy(),
            p3d["focal_ndc"][i].numpy(),
            p3d["principal_ndc"][i].numpy(),
            cams.image_hw[i].numpy(),
            X,
        )
        uv_gl = _proj_opengl(gl[i], cams.focal_px[i].numpy(), cams.principal_px[i].numpy(), X)
        uv_lib = cams[i].project(torch.tensor(X)[None])[0].numpy()
        np.testing.assert_allclose(uv_p3d, uv_cv, atol=1e-9)
        np.testing.assert_allclose(uv_gl, uv_cv, atol=1e-9)
        np.testing.assert_allclose(uv_lib, uv_cv, atol=1e-9)
        assert 0 < uv_cv[0] < 160 and 0 < uv_cv[1] < 120  # the origin is in view


def test_p3d_formulas_by_hand():
    cams = _look_at_cams(3, 1)
    p3d = cams.to_pytorch3d()
    F = np.diag([-1.0, -1.0, 1.0])
    for i in range(3):
        np.testing.assert_allclose(
            p3d["R"][i].numpy(), (F @ cams.R_cam_from_world[i].numpy()).T, atol=1e-12
        )
        np.testing.assert_allclose(
            p3d["T"][i].numpy(), F @ cams.t_cam_from_world[i].numpy(), atol=1e-12
        )
    s = 60.0
    np.testing.assert_allclose(p3d["focal_ndc"][0].numpy(), [150 / s, 155 / s])
    np.testing.assert_allclose(p3d["principal_ndc"][0].numpy(), [(80 - 82) / s, (60 - 58.5) / s])


def test_camera_centres_solve_r_c_plus_t_zero():
    cams = _look_at_cams(5, 6)
    R, t = cams.R_cam_from_world.numpy(), cams.t_cam_from_world.numpy()
    C = camera_centres(cams.R_cam_from_world, cams.t_cam_from_world)
    for i in range(5):
        np.testing.assert_allclose(C[i].numpy(), np.linalg.solve(R[i], -t[i]), atol=1e-12)
    torch.testing.assert_close(cams.centers_world, C, rtol=0, atol=0)


def test_pose_only_p3d_helpers_by_hand():
    """The R, T helpers (used where the intrinsics are not isotropic NDC) match the formulas."""
    cams = _look_at_cams(4, 5)
    F = np.diag([-1.0, -1.0, 1.0])
    R, T = opencv_to_pytorch3d(cams.R_cam_from_world, cams.t_cam_from_world)
    for i in range(4):
        np.testing.assert_allclose(R[i].numpy(), (F @ cams.R_cam_from_world[i].numpy()).T,
                                   atol=1e-12)
        np.testing.assert_allclose(T[i].numpy(), F @ cams.t_cam_from_world[i].numpy(), atol=1e-12)
        X = np.array([0.3, -0.2, 0.5])
        np.testing.assert_allclose(X @ R[i].numpy() + T[i].numpy(),
                                   F @ (cams.R_cam_from_world[i].numpy() @ X
                                        + cams.t_cam_from_world[i].numpy()), atol=1e-12)
    R_cv, t_cv = pytorch3d_to_opencv(R, T)
    torch.testing.assert_close(R_cv, cams.R_cam_from_world, rtol=0, atol=1e-12)
    torch.testing.assert_close(t_cv, cams.t_cam_from_world, rtol=0, atol=1e-12)


@pytest.mark.parametrize("a,b", list(itertools.permutations(["opencv", "pytorch3d", "opengl"], 2)))
def test_round_trips_between_every_pair(a, b):
    cams = _look_at_cams(8, 2)
    via_a = _to_all(cams)[a]
    back = _to_all(_to_all(via_a)[b])["opencv"]
    for name in ("R_cam_from_world", "t_cam_from_world", "focal_px", "principal_px", "image_hw"):
        assert torch.allclose(getattr(back, name), getattr(cams, name), atol=1e-6), name
    # and the opengl matrix is c2w_cv @ diag(1,-1,-1,1)
    c2w_cv = torch.linalg.inv(cams.to_cam_from_world_4x4())
    assert torch.allclose(
        cams.to_opengl_c2w(),
        c2w_cv @ torch.diag(torch.tensor([1.0, -1, -1, 1], dtype=torch.float64)),
        atol=1e-12,
    )


def test_shape_errors():
    with pytest.raises(ValueError, match="t_cam_from_world"):
        Cameras(
            torch.eye(3)[None],
            torch.zeros(2, 3),
            torch.ones(1, 2),
            torch.ones(1, 2),
            torch.ones(1, 2),
        )
    bad = Cameras(
        torch.eye(3)[None] * 2,
        torch.zeros(1, 3),
        torch.ones(1, 2),
        torch.ones(1, 2),
        torch.ones(1, 2),
    )
    with pytest.raises(ValueError, match="not a rotation"):
        bad.validate()


def test_reference_frame_and_median_scale():
    cams = _look_at_cams(5, 3)
    R, t = cams.R_cam_from_world, cams.t_cam_from_world
    Rc, tc, scale = canonicalize(R, t)
    assert torch.allclose(Rc[0], torch.eye(3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(tc[0], torch.zeros(3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(tc.norm(dim=-1).median(), torch.tensor(1.0, dtype=torch.float64))
    # relative poses are preserved: R_j R_i^T and the direction of t_j - R_ij t_i
    for i, j in [(1, 2), (3, 4), (0, 4)]:
        Rij = R[j] @ R[i].T
        assert torch.allclose(Rc[j] @ Rc[i].T, Rij, atol=1e-10)
        tij = t[j] - Rij @ t[i]
        tij_c = tc[j] - Rij @ tc[i]
        assert torch.allclose(tij_c * scale, tij, atol=1e-10)


def test_row_vector_rule_of_protocol():
    """R_i' = R_0^T R_i, T_i' = T_i - T_0 R_0^T R_i in PyTorch3D row form equals ours.

    Our reference frame is the reference camera's OpenCV frame, the rule's is its PyTorch3D
    frame; the two worlds differ by F = diag(-1, -1, 1), so R_ours = F R_rule and T is equal.
    """
    cams = _look_at_cams(4, 4)
    p3d = cams.to_pytorch3d()
    Rp, Tp = p3d["R"].numpy(), p3d["T"].numpy()
    Rc, tc = to_reference_frame(cams.R_cam_from_world, cams.t_cam_from_world)
    back = Cameras(Rc, tc, cams.focal_px, cams.principal_px, cams.image_hw).to_pytorch3d()
    for i in range(4):
        Ri = Rp[0].T @ Rp[i]
        Ti = Tp[i] - Tp[0] @ Rp[0].T @ Rp[i]
        np.testing.assert_allclose(back["R"][i].numpy(), np.diag([-1.0, -1, 1]) @ Ri, atol=1e-10)
        np.testing.assert_allclose(back["T"][i].numpy(), Ti, atol=1e-10)


def test_optical_axis_rule():
    cams = _look_at_cams(6, 5)  # all look at the world origin
    p = optical_axes_intersection(cams.R_cam_from_world, cams.t_cam_from_world)
    assert torch.allclose(p, torch.zeros(3, dtype=torch.float64), atol=1e-9)
    R, t, scale = canonicalize(
        cams.R_cam_from_world, cams.t_cam_from_world, scale_rule="optical_axis"
    )
    C = -(R.transpose(-1, -2) @ t[..., None])[..., 0]
    assert torch.allclose(C[0].norm(), torch.tensor(1.0, dtype=torch.float64))
    # the new origin is the intersection point: every optical axis passes through it
    p2 = optical_axes_intersection(R, t)
    assert p2.norm() < 1e-9


def test_median_scale_two_cameras():
    """N = 2: the median of (0, |t_1|) is |t_1| / 2, as numpy computes it."""
    R = torch.eye(3, dtype=torch.float64).expand(2, 3, 3).clone()
    t = torch.tensor([[0.0, 0.0, 0.0], [3.0, 0.0, 4.0]], dtype=torch.float64)
    _, tc, scale = canonicalize(R, t)
    assert scale.item() == pytest.approx(2.5)
    assert tc[1].norm().item() == pytest.approx(2.0)


def test_degenerate_scale_raises():
    R = torch.eye(3).expand(3, 3, 3).clone()
    with pytest.raises(ValueError, match="scale"):
        canonicalize(R, torch.zeros(3, 3))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_property_roundtrip_random_poses(seed):
    rng = np.random.default_rng(seed)
    R = torch.tensor(Rotation.random(4, random_state=seed).as_matrix())
    t = torch.tensor(rng.normal(size=(4, 3)) * 3)
    cams = Cameras(
        R,
        t,
        torch.tensor(rng.uniform(50, 300, (4, 2))),
        torch.tensor(rng.uniform(20, 100, (4, 2))),
        torch.tensor([[100.0, 140.0]] * 4, dtype=torch.float64),
    )
    for conv in _to_all(cams).values():
        assert torch.allclose(conv.R_cam_from_world, R, atol=1e-9)
        assert torch.allclose(conv.t_cam_from_world, t, atol=1e-9)
