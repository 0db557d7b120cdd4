"""Trunk baselines (posereg, diffusion) and the quacamfm-lerp alias: training on the tiny preset,
valid outputs through the eval harness, the DDPM schedule and forward process."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from quacamfm.configs.model import ModelConfig
from quacamfm.data.datasets import build_dataset
from quacamfm.evaluation.runner import run_eval
from quacamfm.flow import NORMALIZED
from quacamfm.geometry.quaternion import quat_to_rotmat
from quacamfm.methods import CATALOG, build_model, build_predictor, method_of_config
from quacamfm.models.diffusion import DiffusionModel, linear_beta_schedule
from quacamfm.models.pose_flow import PoseFlowModel
from quacamfm.models.posereg import PoseRegModel, rot6d_to_rotmat
from quacamfm.training import Trainer, apply_overrides, get_preset, load_checkpoint


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache") / "features"


def _train(method, synth_root, cache_dir, out):
    cfg = apply_overrides(get_preset("tiny"), {
        "data.root": str(synth_root), "out_dir": str(out), "feature_cache_dir": str(cache_dir),
        "model.method": method, "optim.total_steps": 4, "ckpt_every": 4})
    res = Trainer(cfg).fit()
    assert res.step == 4
    return out


def _check_poses(R, t):
    R = R.double()
    eye = torch.eye(3, dtype=torch.float64).expand_as(R)
    assert torch.allclose(R @ R.transpose(-1, -2), eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(R.shape[:-2], dtype=torch.float64),
                          atol=1e-5)
    assert torch.isfinite(t).all()


def test_catalog_entries():
    assert CATALOG["posereg"].model is PoseRegModel and CATALOG["diffusion"].model is DiffusionModel
    # one identity: QuacamFM-lerp is the QuacamFM model with the lerp path
    assert CATALOG["quacamfm-lerp"].model is PoseFlowModel
    assert CATALOG["quacamfm-lerp"].config["rotation_path"] == "lerp"
    for name in ("posereg", "diffusion", "colmap", "quacamfm-guided", "quacamfm-lerp", "medoid",
                 "consensus", "oracle", "random", "quacamfm"):
        assert name in CATALOG
    with pytest.raises(ValueError, match="needs a checkpoint"):
        build_predictor("posereg")
    with pytest.raises(FileNotFoundError):
        build_predictor("diffusion:/nonexistent/run")
    m = build_model(ModelConfig(method="quacamfm-lerp", backbone="tiny_cnn",
                                backbone_weights="random", d_model=16, num_heads=2, ffn_dim=32,
                                num_layers=1, image_size=32, feature_grid=1,
                                feature_scales=(1.0,)), build_backbone=False)
    assert m.cfg.rotation_path == "lerp" and m.path.manifold is NORMALIZED
    assert (m.cfg.method, method_of_config(m.cfg)) == ("quacamfm", "quacamfm-lerp")


@pytest.mark.parametrize("method", ["posereg", "diffusion", "quacamfm-lerp"])
def test_baseline_trains_tiny_and_evaluates(method, synth_root, cache_dir, tmp_path):
    run = _train(method, synth_root, cache_dir, tmp_path / method)
    model, cfg = load_checkpoint(run, build_backbone=False)
    assert isinstance(model, CATALOG[method].model) and method_of_config(cfg.model) == method
    feats = torch.randn(2, 3, model.feat_dim)
    g = torch.Generator().manual_seed(0)
    out = model.sample(feats, 3, g, steps=None if method != "quacamfm-lerp" else 5)
    # (B, K, N, ...) with B = 2, K = 3, N = 3
    assert out.R_cam_from_world.shape == (2, 3, 3, 3, 3)
    assert out.t_cam_from_world.shape == (2, 3, 3, 3)
    _check_poses(out.R_cam_from_world, out.t_cam_from_world)
    # frame 0 is the reference (identity) after re-canonicalisation
    assert torch.allclose(out.R_cam_from_world[:, :, 0].double(),
                          torch.eye(3, dtype=torch.float64).expand(2, 3, 3, 3), atol=1e-5)
    if method == "posereg":  # deterministic: K identical hypotheses
        assert torch.equal(out.q[:, 0], out.q[:, 2])
    if method == "diffusion":  # stochastic: hypotheses differ, and the same seed repeats
        assert not torch.allclose(out.q[:, 0], out.q[:, 1])
        again = model.sample(feats, 3, torch.Generator().manual_seed(0))
        assert torch.equal(again.q, out.q)
        assert (out.q[..., 3] >= 0).all()
        # steps / solver do not change the DDPM (always its 100 steps)
        other = model.sample(feats, 3, torch.Generator().manual_seed(0), steps=30, solver="heun")
        assert torch.equal(other.q, out.q)
    items = [build_dataset(f"synthetic:{synth_root}", "test", 3, image_size=32)[0]]
    res = run_eval(f"{method}:{run}", items, num_frames=3, num_hypotheses=2, steps=5)
    rows = [r for r in res["results"] if r["selection"] == "first"]
    assert rows and all(np.isfinite(v) for r in rows for v in r["mean"].values()
                        if v is not None)
    pred = build_predictor(f"{method}:{run}", steps=5)
    item = {"images": torch.rand(4, 3, 32, 32), "R_cam_from_world": torch.eye(3).repeat(4, 1, 1)}
    p = pred.predict(item, 2, torch.Generator().manual_seed(1))
    _check_poses(p.R_cam_from_world, p.t_cam_from_world)
    assert p.valid.all()
    floor = pred.floor_parts(item, 2, torch.Generator().manual_seed(1))
    assert floor["steps"] == {"posereg": 1, "diffusion": 100, "quacamfm-lerp": 5}[method]


def test_cli_train_method_names(synth_root, cache_dir, tmp_path, capsys):
    from quacamfm.cli.main import main as cli_main
    from quacamfm.training import load_config

    for method in ("quacamfm-lerp", "posereg"):
        out = tmp_path / method
        args = ["train", "--preset", "tiny", "--data", str(synth_root), "--out", str(out),
                "--steps", "2", "--method", method, "--set", f"feature_cache_dir={cache_dir}"]
        assert cli_main(args) == 0
        cfg = load_config(out / "config.json")
        if method == "quacamfm-lerp":  # normalised to QuacamFM with the lerp path
            assert (cfg.model.method, cfg.model.rotation_path) == ("quacamfm", "lerp")
        else:
            assert cfg.model.method == "posereg"
        pred = build_predictor(f"{method}:{out}")
        assert pred.config["method"] == method  # one identity, in the API and the CLI alike
        model, cfg = load_checkpoint(out)
        assert isinstance(model, CATALOG[method].model)
        assert method_of_config(cfg.model) == method
        other = "posereg" if method == "quacamfm-lerp" else "quacamfm-lerp"
        with pytest.raises(ValueError, match=f"holds a '{method}' model"):
            build_predictor(f"{other}:{out}")
    capsys.readouterr()


def test_wrong_checkpoint_kind_refused(synth_root, cache_dir, tmp_path):
    run = _train("posereg", synth_root, cache_dir, tmp_path / "pr")
    with pytest.raises(ValueError, match="needs a 'diffusion' checkpoint.*holds a 'posereg'"):
        build_predictor(f"diffusion:{run}")
    with pytest.raises(ValueError, match="lerp"):
        build_predictor(f"quacamfm-lerp:{run}")


def test_beta_schedule_endpoints_and_alpha_bar():
    betas, abar = linear_beta_schedule()
    assert betas.shape == (100,)
    assert betas[0].item() == pytest.approx(1e-4) and betas[-1].item() == pytest.approx(0.1)
    assert np.allclose(np.diff(betas.numpy()), (0.1 - 1e-4) / 99)
    ref, acc = [], 1.0
    for b in betas.tolist():
        acc *= 1.0 - b
        ref.append(acc)
    assert np.allclose(abar.numpy(), ref, rtol=1e-12)
    with pytest.raises(ValueError):
        linear_beta_schedule(10, 0.2, 0.1)


def _tiny_diffusion():
    cfg = ModelConfig(method="diffusion", backbone="tiny_cnn", backbone_weights="random",
                      d_model=16, num_heads=2, ffn_dim=32, num_layers=1, image_size=32,
                      feature_grid=1, feature_scales=(1.0,))
    return DiffusionModel(cfg, build_backbone=False, feat_dim=8)


def test_forward_process_matches_markov_chain():
    """q(x_n | x_0) in closed form equals running the chain x_m = sqrt(1 - b_m) x_{m-1} +
    sqrt(b_m) z_m from x_0 (moments over many draws)."""
    model = _tiny_diffusion()
    g = torch.Generator().manual_seed(0)
    M = 20000
    x0 = torch.tensor([0.7, -1.2, 0.3, 0.0, 0.6, 0.0, 0.8], dtype=torch.float64)
    betas = linear_beta_schedule()[0]
    for n in (0, 10, 60, 99):
        x = x0.expand(M, 7).clone()
        for m in range(n + 1):
            x = (1 - betas[m]).sqrt() * x + betas[m].sqrt() * torch.randn(M, 7, generator=g,
                                                                          dtype=torch.float64)
        eps = torch.randn(M, 1, 7, generator=g)
        xc = model.q_sample(x0.float().expand(M, 1, 7), torch.full((M,), n), eps)[:, 0].double()
        for a in (x, xc):
            ab = float(torch.prod(1 - betas[: n + 1]))
            assert torch.allclose(a.mean(0), np.sqrt(ab) * x0, atol=0.03)
            assert torch.allclose(a.var(0), torch.full((7,), 1 - ab, dtype=torch.float64),
                                  atol=0.03 + 0.03 * (1 - ab))


def test_q_sample_exact_closed_form():
    model = _tiny_diffusion()
    g = torch.Generator().manual_seed(1)
    x0 = torch.randn(4, 3, 7, generator=g)
    eps = torch.randn(4, 3, 7, generator=g)
    n = torch.tensor([0, 9, 50, 99])
    b = np.linspace(1e-4, 0.1, 100)
    ab = np.array([np.prod(1 - b[: k + 1]) for k in n.tolist()])
    ref = np.sqrt(ab)[:, None, None] * x0.numpy() + np.sqrt(1 - ab)[:, None, None] * eps.numpy()
    assert np.allclose(model.q_sample(x0, n, eps).numpy(), ref, atol=1e-6)


def test_ddpm_sampling_with_oracle_noise_recovers_the_data_point():
    """For a point-mass data distribution the exact noise is (x_n - sqrt(abar_n) x0) /
    sqrt(1 - abar_n); ancestral sampling with it must land on x0 (the last step is exact)."""
    model = _tiny_diffusion()
    R = torch.tensor([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]])
    from scipy.spatial.transform import Rotation

    R2 = torch.tensor(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), dtype=torch.float32)
    R_gt = torch.stack([R, R2])[None]
    t_gt = torch.tensor([[[0.0, 0, 0], [0.5, -0.1, 1.0]]])
    x0 = model.poses_to_state(R_gt, t_gt)  # (1, 2, 7)
    abar = model.alpha_bars

    def oracle(feats, x, n):
        ab = abar[n][:, None, None]
        return (x - ab.sqrt() * x0) / (1 - ab).sqrt()

    model.denoise = oracle
    out = model.sample(torch.zeros(1, 2, 8), 3, torch.Generator().manual_seed(5))
    assert torch.allclose(out.R_cam_from_world[0], R_gt.expand(3, 2, 3, 3), atol=1e-4)
    assert torch.allclose(out.t_cam_from_world[0], t_gt.expand(3, 2, 3), atol=1e-4)
    assert torch.allclose(quat_to_rotmat(out.q), out.R_cam_from_world)


def test_rot6d_and_posereg_loss_zero_at_target():
    from scipy.spatial.transform import Rotation

    Rm = torch.tensor(Rotation.random(5, random_state=0).as_matrix())
    x = torch.cat([Rm[..., :, 0] * 2.0, Rm[..., :, 1] + 0.3 * Rm[..., :, 0]], -1)
    assert torch.allclose(rot6d_to_rotmat(x), Rm, atol=1e-10)
    cfg = ModelConfig(method="posereg", backbone="tiny_cnn", backbone_weights="random",
                      d_model=16, num_heads=2, ffn_dim=32, num_layers=1, image_size=32,
                      feature_grid=1, feature_scales=(1.0,))
    model = PoseRegModel(cfg, build_backbone=False, feat_dim=8)
    feats = torch.randn(2, 3, 8)
    R_hat, t_hat = model.regress(feats)
    loss, parts = model.compute_loss({"features": feats, "R_cam_from_world": R_hat.detach(),
                                      "t_cam_from_world": t_hat.detach()},
                                     torch.Generator().manual_seed(0))
    assert float(loss.detach()) < 1e-6 and set(parts) == {"rot", "trans"}
    loss, parts = model.compute_loss({"features": feats, "R_cam_from_world": R_hat.detach(),
                                      "t_cam_from_world": t_hat.detach() + 1.0},
                                     torch.Generator().manual_seed(0))
    assert float(loss.detach()) == pytest.approx(2.0, rel=1e-4)  # w_trans (2.0) * 1.0
