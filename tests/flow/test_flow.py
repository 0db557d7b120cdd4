"""Flow paths, priors and solvers: analytic cases with known answers."""

import math

import pytest
import roma
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from quacamfm.flow import LerpQuatPath, PosePrior, SlerpPath, TranslationLerpPath, integrate
from quacamfm.flow.solvers import rotation_step
from quacamfm.geometry.quaternion import quat_exp, quat_geodesic, quat_mul

DEG = 180 / math.pi


def _pairs(n, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    q0, tau0 = PosePrior().sample((n,), g, dtype=dtype)
    q1 = roma.random_unitquat(n, generator=g, dtype=dtype)
    tau1 = torch.randn(n, 3, generator=g, dtype=dtype)
    return q0, tau0, q1, tau1


def _constant(v_rot, v_trans):
    return lambda q, tau, t: (v_rot, v_trans)


@pytest.mark.parametrize("dtype,tol_deg", [(torch.float32, 2e-3), (torch.float64, 1e-9)])
@pytest.mark.parametrize("steps", [1, 7, 30])
@pytest.mark.parametrize("method", ["euler", "heun", "midpoint"])
def test_constant_omega_lands_on_target(dtype, tol_deg, steps, method):
    """The factor-of-two trap: constant omega* = Log(q0^-1 q1) integrated over [0,1] reaches q1."""
    q0, tau0, q1, tau1 = _pairs(2000, dtype)
    path = SlerpPath()
    omega = path.angular_velocity(q0, q1)
    res = integrate(_constant(omega, tau1 - tau0), q0, tau0, steps=steps, method=method)
    err = quat_geodesic(res.q, q1) * DEG
    assert err.max() < tol_deg
    assert torch.allclose(res.tau, tau1, atol=1e-5 if dtype == torch.float32 else 1e-12)


def test_half_angle_log_would_fail():
    """Documents the trap: stepping with the vector part of the quaternion log reaches half way."""
    q0, _, q1, _ = _pairs(500, torch.float64)
    d = quat_mul(roma.quat_conjugation(q0), q1)
    half = SlerpPath.angular_velocity(q0, q1) / 2  # vector part of the quaternion logarithm
    res = integrate(
        _constant(half, torch.zeros(500, 3, dtype=torch.float64)),
        q0,
        torch.zeros(500, 3, dtype=torch.float64),
        steps=30,
    )
    err = quat_geodesic(res.q, q1) * DEG
    rel_angle = 2 * torch.atan2(d[:, :3].norm(dim=-1), d[:, 3].abs()) * DEG
    assert torch.allclose(err, rel_angle / 2, atol=1e-6)


def test_unit_norm_along_trajectory():
    q0, tau0, q1, tau1 = _pairs(500, torch.float32, seed=1)
    g = torch.Generator().manual_seed(3)
    w = torch.randn(500, 3, generator=g) * 3  # arbitrary, time-varying velocity field
    res = integrate(
        lambda q, tau, t: (w * math.cos(5 * t) + q[..., :3], tau),
        q0,
        tau0,
        steps=30,
        method="heun",
        record=True,
    )
    assert res.q_traj.shape == (31, 500, 4)
    assert (res.q_traj.norm(dim=-1) - 1).abs().max() < 1e-5
    assert torch.equal(res.q_traj[0], q0)
    assert torch.equal(res.q_traj[-1], res.q)


def test_slerp_path_endpoints_and_constant_velocity():
    q0, _, q1, _ = _pairs(200, torch.float64, seed=2)
    p = SlerpPath()
    s0, s1 = p.sample(q0, q1, 0.0), p.sample(q0, q1, 1.0)
    assert torch.allclose(s0.x_t, q0, atol=1e-15)
    assert (quat_geodesic(s1.x_t, q1) * DEG).max() < 1e-9
    t = torch.rand(200, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    st_ = p.sample(q0, q1, t)
    # omega* is the same at every t, and q_t lies at fraction t of the geodesic
    assert torch.allclose(st_.velocity, s0.velocity)
    total = quat_geodesic(q0, q1)
    assert torch.allclose(quat_geodesic(q0, st_.x_t), t * total, atol=1e-9)


def test_omega_sign_invariant():
    q0, _, q1, _ = _pairs(300, torch.float64, seed=4)
    w = SlerpPath.angular_velocity(q0, q1)
    for a, b in ((-q0, q1), (q0, -q1), (-q0, -q1)):
        assert torch.allclose(SlerpPath.angular_velocity(a, b), w, atol=1e-12)


def test_lerp_with_exact_target_does_not_land():
    """Why the constraint matters: lerp + renormalisation misses q1 even with the exact target.

    Measured over 20,000 random pairs with 30 steps: median about 13 degrees, 90th percentile
    about 27, while the slerp path lands within 1e-4 degrees.
    """
    n = 20000
    g = torch.Generator().manual_seed(0)
    q0 = roma.random_unitquat(n, generator=g, dtype=torch.float64)
    q1 = roma.random_unitquat(n, generator=g, dtype=torch.float64)
    zeros = torch.zeros(n, 3, dtype=torch.float64)
    lerp = LerpQuatPath().sample(q0, q1, 0.0)
    res = integrate(_constant(lerp.velocity, zeros), q0, zeros, steps=30, manifold="normalized")
    err = quat_geodesic(res.q, q1) * DEG
    assert 11.0 < err.median() < 15.0
    assert 24.0 < err.quantile(0.9) < 30.0
    omega = SlerpPath.angular_velocity(q0, q1)
    res_s = integrate(_constant(omega, zeros), q0, zeros, steps=30)
    assert (quat_geodesic(res_s.q, q1) * DEG).max() < 1e-4


def test_lerp_path_shortest_hemisphere_and_sign_dependence():
    q0, _, q1, _ = _pairs(100, torch.float64, seed=5)
    p = LerpQuatPath()
    a, b = p.sample(q0, q1, 0.5), p.sample(q0, -q1, 0.5)
    assert torch.allclose(a.x_t, b.x_t) and torch.allclose(a.velocity, b.velocity)
    c = p.sample(-q0, q1, 0.5)  # the 4-d target flips with the state's sign
    assert torch.allclose(c.velocity, -a.velocity)


def test_translation_path():
    tau0 = torch.zeros(4, 3)
    tau1 = torch.ones(4, 3)
    s = TranslationLerpPath().sample(tau0, tau1, torch.full((4,), 0.25))
    assert torch.allclose(s.x_t, torch.full((4, 3), 0.25))
    assert torch.allclose(s.velocity, tau1)
    with pytest.raises(ValueError, match="NaN"):
        TranslationLerpPath().sample(tau0, tau1 * float("nan"), 0.5)


def test_second_order_beats_euler_on_curved_field():
    """On a time-varying rotation about a fixed axis the exact answer is known in closed form."""
    axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    q0 = torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=torch.float64)
    tau0 = torch.zeros(1, 3, dtype=torch.float64)
    field = lambda q, tau, t: ((3 * t**2) * axis[None], torch.zeros_like(tau))  # noqa: E731
    exact = quat_exp(axis[None] * 1.0)  # angle = integral of 3 t^2 = 1
    errs = {
        m: quat_geodesic(integrate(field, q0, tau0, steps=10, method=m).q, exact).item()
        for m in ("euler", "heun", "midpoint")
    }
    assert errs["heun"] < errs["euler"] / 5
    assert errs["midpoint"] < errs["euler"] / 5


def test_prior_reproducible_and_distribution():
    a = PosePrior().sample((1000,), torch.Generator().manual_seed(7))
    b = PosePrior().sample((1000,), torch.Generator().manual_seed(7))
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    q, tau = PosePrior().sample((20000,), torch.Generator().manual_seed(1), dtype=torch.float64)
    # angle of Exp(theta), theta ~ N(0, I3): |theta| is chi with 3 dof, mean 2 sqrt(2/pi)
    ang = roma.unitquat_to_rotvec(q).norm(dim=-1)
    assert abs(tau.std().item() - 1) < 0.03
    assert ang.max() <= math.pi + 1e-9
    with pytest.raises(TypeError):
        PosePrior().sample((3,), None)


def test_prior_scale_scales_the_same_draws():
    """``scale`` multiplies theta0 and tau0 of the same generator state; 0 is the identity and
    the origin; values outside [0, 1] are refused by name."""
    g = torch.Generator().manual_seed(3)
    theta = torch.randn((500, 3), generator=g, dtype=torch.float64)  # the prior's two draws
    tau = torch.randn((500, 3), generator=g, dtype=torch.float64)
    for scale in (1.0, 0.5, 0.25):
        q, t = PosePrior().sample((500,), torch.Generator().manual_seed(3), dtype=torch.float64,
                                  scale=scale)
        assert torch.allclose(q, quat_exp(scale * theta), atol=1e-12)
        assert torch.allclose(t, scale * tau, atol=1e-12)
    q0, tau0 = PosePrior().sample((4, 3), torch.Generator().manual_seed(3), scale=0)
    assert torch.equal(q0, torch.tensor([0.0, 0, 0, 1]).expand(4, 3, 4))
    assert torch.equal(tau0, torch.zeros(4, 3, 3))
    for bad in (-0.1, 1.5, float("nan"), "a"):
        with pytest.raises(ValueError, match="prior scale"):
            PosePrior().sample((3,), torch.Generator().manual_seed(0), scale=bad)


def test_solver_bad_inputs():
    q0 = torch.tensor([[0.0, 0, 0, 1]])
    with pytest.raises(ValueError, match="steps"):
        integrate(_constant(torch.zeros(1, 3), torch.zeros(1, 3)), q0, torch.zeros(1, 3), steps=0)
    with pytest.raises(ValueError, match="batch"):
        integrate(_constant(torch.zeros(1, 3), torch.zeros(1, 3)), q0, torch.zeros(2, 3))
    with pytest.raises(ValueError, match="angular"):
        rotation_step(q0, torch.zeros(1, 4), 0.1, "sphere")
    with pytest.raises(ValueError, match="not a unit"):
        SlerpPath().sample(q0 * 2, q0, 0.5)
    with pytest.raises(ValueError, match="NaN"):
        SlerpPath().sample(q0 * float("nan"), q0, 0.5)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 40), st.integers(0, 10_000))
def test_property_any_step_count_lands(steps, seed):
    q0, tau0, q1, tau1 = _pairs(16, torch.float64, seed=seed)
    omega = SlerpPath.angular_velocity(q0, q1)
    res = integrate(_constant(omega, tau1 - tau0), q0, tau0, steps=steps)
    assert (quat_geodesic(res.q, q1) * DEG).max() < 1e-8
