"""Tests of the QuacamFM model: config, trunk, velocity field, loss, sampling, and learning."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from toy_scene import fit_losses

from quacamfm.configs.model import ModelConfig, field_help
from quacamfm.flow import SPHERE
from quacamfm.geometry.quaternion import rotmat_to_quat
from quacamfm.methods import CATALOG, build_model, method_of_config
from quacamfm.models.base import SampleOutput, recanonicalize
from quacamfm.models.pose_flow import PoseFlowModel
from quacamfm.models.velocity import FrameTokenTransformer

torch.set_num_threads(1)

D = 12  # feature size of the feature-only models (the oracle tests store R1, tau1 in it)


def tiny_cfg(path: str = "slerp", **kw) -> ModelConfig:
    base = dict(
        rotation_path=path, d_model=32, num_layers=2, num_heads=4, ffn_dim=64, time_repeats=2
    )
    base.update(kw)
    return ModelConfig(**base)


def tiny_model(path: str = "slerp", seed: int = 0, **kw) -> PoseFlowModel:
    torch.manual_seed(seed)
    return PoseFlowModel(tiny_cfg(path, **kw), build_backbone=False, feat_dim=D)


def scipy_rotations(n: int, seed: int) -> torch.Tensor:
    return torch.from_numpy(Rotation.random(n, random_state=seed).as_matrix()).float()


def canonical_targets(B: int, N: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Random cam_from_world poses moved to frame 0's frame with numpy (independent of the
    package): R_i' = R_i R_0^T, t_i' = t_i - R_i' t_0."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(B * N, random_state=seed).as_matrix().reshape(B, N, 3, 3)
    t = rng.normal(size=(B, N, 3))
    Rc = R @ np.swapaxes(R[:, :1], -1, -2)
    tc = t - np.einsum("bnij,bj->bni", Rc, t[:, 0])
    return torch.from_numpy(Rc).float(), torch.from_numpy(tc).float()


def rel_rot_errors_deg(R_pred: np.ndarray, R_gt: np.ndarray) -> np.ndarray:
    """Angles (degrees) between predicted and true relative rotations R_i R_j^T, all i < j."""
    n = R_gt.shape[-3]
    errs = []
    for i in range(n):
        for j in range(i + 1, n):
            rp = R_pred[..., i, :, :] @ np.swapaxes(R_pred[..., j, :, :], -1, -2)
            rg = R_gt[..., i, :, :] @ np.swapaxes(R_gt[..., j, :, :], -1, -2)
            d = np.swapaxes(rp, -1, -2) @ rg
            errs.append(Rotation.from_matrix(d.reshape(-1, 3, 3)).magnitude())
    return np.degrees(np.concatenate(errs))


# ----------------------------------------------------------------------------- config


def test_config_roundtrip_strict_and_validated():
    cfg = ModelConfig(rotation_path="lerp", d_model=64, feature_scales=[1.0, 0.5])
    d = cfg.to_dict()
    assert d["feature_scales"] == [1.0, 0.5]
    assert ModelConfig.from_dict(d) == cfg
    assert ModelConfig.from_dict(d).feature_scales == (1.0, 0.5)
    with pytest.raises(ValueError, match="bogus"):
        ModelConfig.from_dict({**d, "bogus": 1})
    with pytest.raises(ValueError, match="rotation_path"):
        ModelConfig(rotation_path="euler")
    with pytest.raises(ValueError, match="num_heads"):
        ModelConfig(d_model=30, num_heads=8)
    helps = field_help()
    assert set(helps) == set(d) and all(helps.values())
    # the paper's loss weights are the defaults
    c = ModelConfig()
    assert (c.loss_w_omega, c.loss_w_taudot, c.loss_w_rot, c.loss_w_trans) == (1.0, 1.0, 0.1, 2.0)


def test_catalog_builds_the_model_of_a_config():
    assert CATALOG["quacamfm"].model is PoseFlowModel
    m = build_model(tiny_cfg(), build_backbone=False, feat_dim=D)
    assert isinstance(m, PoseFlowModel) and m.backbone is None
    assert method_of_config(tiny_cfg()) == "quacamfm"
    assert method_of_config(tiny_cfg(rotation_path="lerp")) == "quacamfm-lerp"
    with pytest.raises(ValueError, match="nosuch"):
        build_model(tiny_cfg(method="nosuch"), build_backbone=False, feat_dim=D)


# ----------------------------------------------------------------------------- velocity field


@pytest.mark.parametrize("path,vdim", [("slerp", 3), ("lerp", 4)])
def test_velocity_shapes(path, vdim):
    m = tiny_model(path)
    g = torch.Generator().manual_seed(1)
    B, N = 2, 4
    feats = torch.randn(B, N, D, generator=g)
    q, tau = m.prior.sample((B, N), g)
    v_r, v_t = m.velocity(feats, q, tau, torch.rand(B, generator=g))
    assert v_r.shape == (B, N, vdim) and v_t.shape == (B, N, 3)
    v_r2, _ = m.velocity(feats, q, tau, 0.5)  # float t as the solvers pass it
    assert v_r2.shape == (B, N, vdim)
    with pytest.raises(ValueError, match="feats"):
        m.net(torch.randn(B, N, D + 1), torch.zeros(B, N, m.pose_dim), torch.zeros(B))
    with pytest.raises(ValueError, match="q_t"):
        m.velocity(feats, q[:, :2], tau, 0.5)


def test_slerp_velocity_is_sign_invariant_lerp_is_not():
    g = torch.Generator().manual_seed(2)
    feats = torch.randn(2, 3, D, generator=g)
    for path in ("slerp", "lerp"):
        m = tiny_model(path)
        q, tau = m.prior.sample((2, 3), g)
        t = torch.rand(2, generator=g)
        a_r, a_t = m.velocity(feats, q, tau, t)
        flip = torch.tensor([True, False, True])[None, :, None]  # flip frames 0 and 2
        b_r, b_t = m.velocity(feats, torch.where(flip, -q, q), tau, t)
        if path == "slerp":
            torch.testing.assert_close(a_r, b_r, atol=1e-5, rtol=0)
            torch.testing.assert_close(a_t, b_t, atol=1e-5, rtol=0)
        else:
            assert (a_r - b_r).abs().max() > 1e-3


def test_reference_indicator_breaks_permutation_symmetry():
    """Reordering frames 1..N-1 only reorders the outputs (no positional encoding), while
    moving another frame to index 0 (the reference) changes them."""
    m = tiny_model("slerp")
    g = torch.Generator().manual_seed(3)
    B, N = 2, 4
    feats = torch.randn(B, N, D, generator=g)
    q, tau = m.prior.sample((B, N), g)
    t = torch.rand(B, generator=g)
    v_r, v_t = m.velocity(feats, q, tau, t)

    keep_ref = torch.tensor([0, 3, 1, 2])
    p_r, p_t = m.velocity(feats[:, keep_ref], q[:, keep_ref], tau[:, keep_ref], t)
    torch.testing.assert_close(p_r, v_r[:, keep_ref], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(p_t, v_t[:, keep_ref], atol=1e-5, rtol=1e-4)

    new_ref = torch.tensor([2, 1, 0, 3])
    s_r, s_t = m.velocity(feats[:, new_ref], q[:, new_ref], tau[:, new_ref], t)
    assert (s_r - v_r[:, new_ref]).abs().max() > 1e-3
    assert (s_t - v_t[:, new_ref]).abs().max() > 1e-3


def test_trunk_without_pose_or_time():
    cfg = tiny_cfg()
    net = FrameTokenTransformer(D, 0, {"rot": 6, "trans": 3}, cfg, use_time=False)
    out = net(torch.randn(3, 5, D))
    assert out["rot"].shape == (3, 5, 6) and out["trans"].shape == (3, 5, 3)


# ----------------------------------------------------------------------------- loss


@pytest.mark.parametrize("path", ["slerp", "lerp"])
def test_loss_finite_parts_and_gradients(path):
    m = tiny_model(path)
    g = torch.Generator().manual_seed(4)
    R, t = canonical_targets(3, 4, seed=5)
    batch = {"features": torch.randn(3, 4, D, generator=g), "R_cam_from_world": R,
             "t_cam_from_world": t}
    loss, parts = m.compute_loss(batch, g)
    assert set(parts) == {"omega", "taudot", "rot", "trans"}
    assert loss.ndim == 0 and torch.isfinite(loss)
    expected = parts["omega"] + parts["taudot"] + 0.1 * parts["rot"] + 2.0 * parts["trans"]
    assert loss.item() == pytest.approx(expected, rel=1e-5)
    loss.backward()
    for name, p in m.net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    # reproducible from the generator
    l1, _ = m.compute_loss(batch, torch.Generator().manual_seed(9))
    l2, _ = m.compute_loss(batch, torch.Generator().manual_seed(9))
    assert l1.item() == l2.item()


def _oracle(m: PoseFlowModel):
    """Exact conditional velocity towards the target stored in the features
    (feats = [vec(R1) (9), tau1 (3)]), written from the path definitions with scipy."""

    def velocity(feats, q_t, tau_t, t):
        B, N = feats.shape[:2]
        t = torch.as_tensor(t, dtype=feats.dtype).expand(B)[:, None, None]
        R1 = feats[..., :9].reshape(B, N, 3, 3).double().numpy()
        tau1 = feats[..., 9:]
        q1 = torch.from_numpy(Rotation.from_matrix(R1.reshape(-1, 3, 3)).as_quat())
        q1 = q1.reshape(B, N, 4).float()  # scipy is XYZW too
        if m.path.manifold is SPHERE:
            qt = Rotation.from_quat(q_t.reshape(-1, 4).double().numpy())
            rel = (qt.inv() * Rotation.from_quat(q1.reshape(-1, 4).double().numpy())).as_rotvec()
            v_r = torch.from_numpy(rel).float().reshape(B, N, 3) / (1 - t)
        else:
            s = torch.where((q_t * q1).sum(-1, keepdim=True) < 0, -1.0, 1.0)
            v_r = (s * q1 - q_t) / (1 - t)
        return v_r, (tau1 - tau_t) / (1 - t)

    return velocity


@pytest.mark.parametrize("path", ["slerp", "lerp"])
def test_oracle_velocity_gives_zero_loss_and_exact_samples(path, monkeypatch):
    m = tiny_model(path, time_repeats=3)
    R, t = canonical_targets(2, 4, seed=6)
    feats = torch.cat([R.flatten(-2), t], dim=-1)
    # the image tokens carry the targets unchanged; the field reads them back
    monkeypatch.setattr(m.net, "frame_tokens", lambda f: f)
    monkeypatch.setattr(m, "velocity_from_tokens", _oracle(m))
    batch = {"features": feats, "R_cam_from_world": R, "t_cam_from_world": t}
    loss, parts = m.compute_loss(batch, torch.Generator().manual_seed(7))
    assert loss.item() < 1e-4, parts
    # a zero-loss field integrated with Euler lands on the targets (canonical frame)
    out = m.sample(feats, 3, torch.Generator().manual_seed(8), steps=10)
    Rt = R[:, None].expand(-1, 3, -1, -1, -1)
    torch.testing.assert_close(out.R_cam_from_world, Rt, atol=1e-4, rtol=0)
    torch.testing.assert_close(out.t_cam_from_world, t[:, None].expand(-1, 3, -1, -1),
                               atol=1e-4, rtol=0)


def test_nonfinite_loss_raises_naming_part():
    m = tiny_model()
    R, t = canonical_targets(1, 3, seed=1)
    feats = torch.randn(1, 3, D)
    feats[0, 1, 0] = float("nan")
    with pytest.raises(FloatingPointError, match="omega"):
        m.compute_loss({"features": feats, "R_cam_from_world": R, "t_cam_from_world": t},
                       torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="t_cam_from_world"):
        m.compute_loss({"features": feats, "R_cam_from_world": R}, torch.Generator())
    with pytest.raises(ValueError, match="R_cam_from_world"):
        m.compute_loss({"features": feats.nan_to_num(), "R_cam_from_world": 2 * R,
                        "t_cam_from_world": t}, torch.Generator())


@pytest.mark.parametrize("frozen", [True, False])
def test_backbone_gradients_follow_frozen_flag(frozen):
    torch.manual_seed(0)
    cfg = tiny_cfg(backbone="tiny_cnn", backbone_weights="random", backbone_frozen=frozen,
                   feature_grid=1, feature_scales=(1.0,), image_size=32)
    m = PoseFlowModel(cfg)
    g = torch.Generator().manual_seed(1)
    images = torch.rand(2, 3, 3, 32, 32, generator=g)
    feats = m.encode(images)
    assert feats.shape == (2, 3, m.backbone.feat_dim) and m.feat_dim == m.backbone.feat_dim
    R, t = canonical_targets(2, 3, seed=2)
    loss, _ = m.compute_loss({"images": images, "R_cam_from_world": R, "t_cam_from_world": t}, g)
    loss.backward()
    bb = [p.grad for p in m.backbone.parameters()]
    if frozen:
        assert all(gr is None or gr.abs().sum() == 0 for gr in bb)
    else:
        assert any(gr is not None and gr.abs().sum() > 0 for gr in bb)
    assert all(p.grad is not None for p in m.net.parameters())
    out = m.predict(images, 2, torch.Generator().manual_seed(3), steps=3)
    assert out.q.shape == (2, 2, 3, 4)
    with pytest.raises(ValueError, match="images"):
        m.encode(images[0])


# ----------------------------------------------------------------------------- sampling


def test_recanonicalize_matches_numpy_and_keeps_relative_poses():
    g = torch.Generator().manual_seed(11)
    from quacamfm.geometry.quaternion import quat_exp

    q = quat_exp(torch.randn(2, 4, 3, generator=g))
    tau = torch.randn(2, 4, 3, generator=g)
    qc, tc = recanonicalize(q, tau)
    R = Rotation.from_quat(q.reshape(-1, 4).double().numpy()).as_matrix().reshape(2, 4, 3, 3)
    Rc_ref = R @ np.swapaxes(R[:, :1], -1, -2)
    tc_ref = tau.double().numpy() - np.einsum("bnij,bj->bni", Rc_ref, tau[:, 0].double().numpy())
    Rc = Rotation.from_quat(qc.reshape(-1, 4).double().numpy()).as_matrix().reshape(2, 4, 3, 3)
    np.testing.assert_allclose(Rc, Rc_ref, atol=1e-5)
    np.testing.assert_allclose(tc.numpy(), tc_ref, atol=1e-5)
    np.testing.assert_allclose(np.abs(qc[:, 0].numpy()), [[0, 0, 0, 1]] * 2, atol=1e-6)


@pytest.mark.parametrize("path,solver", [("slerp", "euler"), ("slerp", "heun"),
                                         ("lerp", "midpoint")])
def test_sampling_shapes_reproducible_and_canonical(path, solver):
    m = tiny_model(path)
    g = torch.Generator().manual_seed(12)
    B, K, N, steps = 2, 3, 4, 6
    feats = torch.randn(B, N, D, generator=g)
    out = m.sample(feats, K, torch.Generator().manual_seed(5), steps=steps, solver=solver,
                   record=True)
    assert isinstance(out, SampleOutput)
    assert out.q.shape == (B, K, N, 4) and out.tau.shape == (B, K, N, 3)
    assert out.R_cam_from_world.shape == (B, K, N, 3, 3)
    assert out.t_cam_from_world.shape == (B, K, N, 3)
    assert out.q_traj.shape == (steps + 1, B, K, N, 4)
    assert out.tau_traj.shape == (steps + 1, B, K, N, 3)
    torch.testing.assert_close(out.q_traj.norm(dim=-1), torch.ones(steps + 1, B, K, N))
    torch.testing.assert_close(out.q_traj[-1], out.q)
    # frame 0 is exactly the identity
    eye = torch.eye(3).expand(B, K, 3, 3)
    torch.testing.assert_close(out.R_cam_from_world[:, :, 0], eye, atol=1e-6, rtol=0)
    torch.testing.assert_close(out.t_cam_from_world[:, :, 0], torch.zeros(B, K, 3), atol=1e-6,
                               rtol=0)
    # reproducible from the generator, different for another seed, hypotheses differ
    again = m.sample(feats, K, torch.Generator().manual_seed(5), steps=steps, solver=solver)
    assert torch.equal(again.q, out.q) and torch.equal(again.tau, out.tau)
    other = m.sample(feats, K, torch.Generator().manual_seed(6), steps=steps, solver=solver)
    assert (other.q - out.q).abs().max() > 1e-3
    for k in range(1, K):
        assert (out.R_cam_from_world[:, k, 1:] - out.R_cam_from_world[:, 0, 1:]).abs().max() > 1e-3
    assert not out.q.requires_grad
    with pytest.raises(ValueError, match="num_hypotheses"):
        m.sample(feats, 0, g)


# ----------------------------------------------------------------------------- learning


@pytest.mark.parametrize("path,max_median_deg", [("slerp", 15.0), ("lerp", 45.0)])
def test_model_learns_toy_scenes(path, max_median_deg):
    """4 fixed scenes (random features, fixed random canonical poses, N = 5): the loss falls
    and sampled relative rotations are far better than random ones (~120 deg median)."""
    torch.manual_seed(0)
    cfg = ModelConfig(rotation_path=path, d_model=128, num_layers=1, num_heads=4, ffn_dim=512,
                      time_repeats=8)
    m = PoseFlowModel(cfg, build_backbone=False, feat_dim=16)
    g = torch.Generator().manual_seed(0)
    S, N, steps = 4, 5, 400
    feats = torch.randn(S, N, 16, generator=g)
    R, t = canonical_targets(S, N, seed=21)
    batch = {"features": feats, "R_cam_from_world": R, "t_cam_from_world": t}
    losses = fit_losses(m, batch, g, steps, lr=5e-3, scheduler=lambda opt: (
        torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=5e-3, total_steps=steps,
                                            pct_start=0.15)))
    first, last = np.mean(losses[:10]), np.mean(losses[-10:])
    assert last < 0.4 * first, (first, last)
    m.eval()
    K = 4
    out = m.sample(feats, K, torch.Generator().manual_seed(1), steps=30)
    R_gt = R[:, None].expand(-1, K, -1, -1, -1).numpy()
    err = np.median(rel_rot_errors_deg(out.R_cam_from_world.double().numpy(), R_gt))
    rand = scipy_rotations(S * K * N, seed=3).reshape(S, K, N, 3, 3).numpy()
    err_rand = np.median(rel_rot_errors_deg(rand, R_gt))
    print(f"{path}: median relative rotation error {err:.1f} deg (random {err_rand:.1f} deg)")
    assert err_rand > 90.0
    assert err < max_median_deg


def test_velocity_from_precomputed_tokens_equals_velocity():
    m = tiny_model()
    R, t = canonical_targets(2, 5, seed=3)
    feats = torch.randn(2, 5, D, generator=torch.Generator().manual_seed(1))
    q = rotmat_to_quat(R)
    tt = torch.tensor([0.2, 0.7])
    v1 = m.velocity(feats, q, t, tt)
    v2 = m.velocity_from_tokens(m.net.frame_tokens(feats), q, t, tt)
    for a, b in zip(v1, v2, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    with pytest.raises(ValueError, match="tok must have shape"):
        m.velocity_from_tokens(feats, q, t, tt)


def test_feature_standardization_is_applied_before_the_tokens():
    from quacamfm.models.velocity import set_feature_statistics

    plain = tiny_model()
    std_cfg = ModelConfig(**{**plain.cfg.to_dict(), "feature_standardize": True})
    m = PoseFlowModel(std_cfg, build_backbone=False, feat_dim=D)
    missing = m.load_state_dict(plain.state_dict(), strict=False)
    assert set(missing.missing_keys) == {"net.feat_mean", "net.feat_std"}
    g = torch.Generator().manual_seed(4)
    mean, std = torch.randn(D, generator=g), torch.rand(D, generator=g) + 0.5
    assert set_feature_statistics(m, mean, std) == 1
    feats = torch.randn(2, 3, D, generator=g)
    want = plain.net.frame_tokens((feats - mean) / std)
    torch.testing.assert_close(m.net.frame_tokens(feats), want)
    assert "net.feat_mean" in m.state_dict() and "net.feat_mean" not in plain.state_dict()
    with pytest.raises(ValueError, match="std > 0"):
        m.net.set_feature_statistics(mean, -std)
    with pytest.raises(ValueError, match="no FrameTokenTransformer"):
        set_feature_statistics(plain, mean, std)
