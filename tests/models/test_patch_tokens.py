"""Tests of the patch-token trunk (``ModelConfig.tokens="patch"``): config validation, shapes,
the cells read from the flat feature, frame permutation equivariance, the reference frame,
token reuse, bf16, checkpoints, a toy learning run, and that the default (``"frame"``) trunk is
unchanged."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from tiny_run import untrained_run
from token_trunks import (
    METHODS,
    C,
    D,
    G,
    assert_bf16_autocast_close,
    assert_checkpoint_predicts,
    assert_checkpoint_round_trip,
    assert_equivariant_to_frames_1_to_n,
    assert_frame_0_is_the_reference,
    assert_tokens_reused_over_repeats,
    net_inputs,
    random_targets,
    trunk_cfg,
    trunk_model,
)
from toy_scene import CHANNELS, GRID, toy_loss_drop

from quacamfm.app.assets import default_checkpoint
from quacamfm.configs.model import ModelConfig, field_help
from quacamfm.methods import load_checkpoint
from quacamfm.models.velocity import FrameTokenTransformer, reference_indicator

torch.set_num_threads(1)


def patch_cfg(method: str = "quacamfm", **kw) -> ModelConfig:
    return trunk_cfg("patch", method, **kw)


def patch_model(method: str = "quacamfm", seed: int = 0, feat_dim: int = D, **kw):
    return trunk_model("patch", method, seed, feat_dim, **kw)


# ---------------------------------------------------------------------------- config


def test_config_fields_defaults_and_help():
    cfg = ModelConfig()
    assert (cfg.tokens, cfg.patch_pool) == ("frame", 0)
    h = field_help()
    assert "patch" in h["tokens"] and "divide" in h["patch_pool"]
    c = ModelConfig(feature_grid=4, tokens="patch", patch_pool=2)
    assert ModelConfig.from_dict(c.to_dict()) == c
    # a saved config without the new keys (older checkpoints) takes the defaults
    old = {k: v for k, v in ModelConfig().to_dict().items() if k not in ("tokens", "patch_pool")}
    assert ModelConfig.from_dict(old) == ModelConfig()


@pytest.mark.parametrize("kw,match", [
    ({"tokens": "patch", "feature_grid": 1}, r"tokens='patch' needs feature_grid >= 2.*got "
                                             r"feature_grid=1"),
    ({"tokens": "patch", "feature_grid": 4, "num_layers": 1}, "num_layers >= 2"),
    ({"tokens": "patch", "feature_grid": 4, "patch_pool": 3}, r"patch_pool \(3\) must divide "
                                                              r"feature_grid \(4\)"),
    ({"tokens": "frame", "feature_grid": 4, "patch_pool": 2}, "applies only to tokens='patch'"),
    ({"tokens": "patch", "feature_grid": 4, "patch_pool": -1}, "patch_pool must be"),
    ({"tokens": "patch", "feature_grid": 4, "patch_pool": True}, "patch_pool must be"),
    ({"tokens": "cells"}, "tokens must be one of"),
])
def test_config_rejects_bad_token_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kw)


def test_feature_size_must_be_channels_times_cells():
    with pytest.raises(ValueError, match=r"feat_dim 50 is not divisible by g\*g = 16"):
        FrameTokenTransformer(50, 0, {"x": 1}, patch_cfg(), use_time=False)


# ---------------------------------------------------------------------------- shapes


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("B,N", [(1, 1), (2, 1), (1, 4), (3, 5)])
def test_patch_shapes_loss_and_sampling(method, B, N):
    m = patch_model(method)
    net = m.net
    assert net.tokens == "patch" and net.num_patches == G * G
    feats, pose, t = net_inputs(net, B, N)
    tok = net.frame_tokens(feats)
    assert tok.shape == (B, N, G * G, 32)
    out = net.forward_tokens(tok, pose, t)
    assert set(out) == set(net.out_dims)
    for name, v in out.items():
        assert v.shape == (B, N, net.out_dims[name]) and v.dtype == torch.float32
        assert torch.isfinite(v).all()
    R, tr = random_targets(B, N)
    loss, parts = m.compute_loss({"features": feats, "R_cam_from_world": R,
                                  "t_cam_from_world": tr}, torch.Generator().manual_seed(1))
    loss.backward()
    assert torch.isfinite(loss)
    assert all(p.grad is not None for n_, p in net.named_parameters()
               if not (n_.startswith("pose_embed") and net.pose_embed is None))
    s = m.sample(feats, 3, torch.Generator().manual_seed(2), steps=2)
    assert s.R_cam_from_world.shape == (B, 3, N, 3, 3) and s.t_cam_from_world.shape == (B, 3, N, 3)
    eye = torch.eye(3).expand(B, 3, 3, 3)
    torch.testing.assert_close(s.R_cam_from_world[:, :, 0], eye, atol=1e-5, rtol=0)


@pytest.mark.parametrize("pool,P", [(0, 16), (4, 16), (2, 4), (1, 1)])
def test_patch_pool_gives_the_block_means_of_the_cells(pool, P):
    net = patch_model(patch_pool=pool, feature_standardize=True).net
    g = torch.Generator().manual_seed(0)
    net.set_feature_statistics(torch.randn(D, generator=g), torch.rand(D, generator=g) + 0.5)
    B, N = 2, 3
    feats = torch.randn(B, N, D, generator=g)
    tok = net.frame_tokens(feats)
    assert net.num_patches == P and tok.shape == (B, N, P, 32)
    # independent computation: standardise the flat vector, view as (C, g, g) channel-major,
    # average-pool to k x k, cells row-major
    z = (feats - net.feat_mean) / net.feat_std
    k = pool or G
    cells = F.avg_pool2d(z.reshape(B * N, C, G, G), G // k).reshape(B, N, C, P).transpose(-1, -2)
    want = net.feat_proj(net.feat_norm(cells)) + net.patch_pos
    want = want + reference_indicator(B, N, feats)[..., None] * net.ref_embed
    torch.testing.assert_close(tok, want)
    if pool == 0:  # exactly the reshape of the brief
        torch.testing.assert_close(cells, z.view(B, N, C, G * G).transpose(-1, -2))


# ---------------------------------------------------------------------------- symmetry


@pytest.mark.parametrize("method", ["quacamfm", "posereg"])
def test_equivariant_to_permutations_of_frames_1_to_n(method):
    assert_equivariant_to_frames_1_to_n(patch_model(method, patch_pool=2).net.double().eval())


@pytest.mark.parametrize("method", ["quacamfm", "posereg"])
def test_frame_0_is_the_reference(method):
    assert_frame_0_is_the_reference(patch_model(method).net.double().eval())


def test_frames_see_each_other_through_the_global_layers():
    net = patch_model("posereg").net.eval()
    feats, _, _ = net_inputs(net, 1, 3)
    feats2 = feats.clone()
    feats2[0, 2] += torch.randn(D, generator=torch.Generator().manual_seed(5))  # frame 2 only
    with torch.no_grad():
        a, b = net(feats)["rot"], net(feats2)["rot"]
    assert (a[0, 1] - b[0, 1]).abs().amax() > 1e-4  # frame 1's output moves


# ---------------------------------------------------------------------------- reuse, bf16


@pytest.mark.parametrize("method", ["quacamfm", "diffusion"])
def test_patch_tokens_reused_over_repeats_and_hypotheses(method):
    m = patch_model(method).eval()
    tok = assert_tokens_reused_over_repeats(m, (6, 3, G * G, 32))
    # a frame-mode (B, N, d) tensor is refused by a patch trunk
    _, pose, t = net_inputs(m.net, 2, 3)
    with pytest.raises(ValueError, match=r"tok must have shape \(B, N, 16, 32\)"):
        m.net.forward_tokens(tok[:, :, 0], pose, t)


def test_patch_trunk_under_bf16_autocast():
    assert_bf16_autocast_close(patch_model("quacamfm", feature_standardize=True))


# ---------------------------------------------------------------------------- default, ckpt


def _old_frame_forward(net: FrameTokenTransformer, feats, pose, t):
    """The frame trunk as it was before patch tokens existed (its formula, written out)."""
    B, N, _ = feats.shape
    if net.standardize:
        feats = (feats - net.feat_mean) / net.feat_std
    ref = torch.zeros(B, N, 1)
    ref[:, 0] = 1.0
    tok = net.feat_proj(torch.cat([net.feat_norm(feats), ref], dim=-1))
    if net.pose_embed is not None:
        tok = tok + net.pose_embed(pose)
    if net.time_embed is not None:
        tok = tok + net.time_embed(t)[:, None, :]
    h = net.encoder(tok)
    return {name: head(h) for name, head in net.heads.items()}


@pytest.mark.parametrize("method", METHODS)
def test_default_trunk_is_the_frame_trunk_unchanged(method):
    m = patch_model(method, tokens="frame", feature_grid=2, feature_standardize=True)
    net = m.net.eval()
    assert net.tokens == "frame"
    names = {k.split(".")[0] for k in net.state_dict()}
    assert names <= {"feat_mean", "feat_std", "feat_norm", "feat_proj", "pose_embed",
                     "time_embed", "encoder", "heads"}
    assert net.feat_proj.in_features == D + 1
    g = torch.Generator().manual_seed(0)
    net.set_feature_statistics(torch.randn(D, generator=g), torch.rand(D, generator=g) + 0.5)
    feats, pose, t = net_inputs(net, 2, 3)
    with torch.no_grad():
        got, want = net(feats, pose, t), _old_frame_forward(net, feats, pose, t)
    for k in want:
        assert torch.equal(got[k], want[k]), k


def test_shipped_frame_checkpoint_loads_strictly():
    """The embedded checkpoint was written before patch tokens: it loads (strictly) into the
    default trunk."""
    try:
        path = default_checkpoint()
    except FileNotFoundError:
        pytest.skip("no embedded checkpoint")
    model, cfg = load_checkpoint(path, build_backbone=False)
    assert cfg.model.tokens == "frame" and model.net.tokens == "frame"


def test_patch_checkpoint_round_trip(tmp_path):
    run = untrained_run(tmp_path / "run", tokens="patch", feature_grid=2, num_layers=2,
                        patch_pool=1)
    model, _ = assert_checkpoint_round_trip(run, "patch", patch_pool=1)
    assert model.net.num_patches == 1


@pytest.mark.parametrize("method", ["quacamfm", "diffusion"])
def test_patch_checkpoint_predicts_and_times_its_parts(method, tmp_path):
    """The predictor's per-part timing expands the precomputed tokens over K hypotheses."""
    run = untrained_run(tmp_path / method, tokens="patch", feature_grid=2, num_layers=2,
                        method=method)
    assert_checkpoint_predicts(run, method)


# ---------------------------------------------------------------------------- learning


def test_patch_trunk_learns_a_toy_scene():
    """Like tests/models/test_models_learn.py, with patch tokens: features that encode the
    cameras (a random linear map of the pose) on a 2 x 2 grid of 6 channels; the loss falls."""
    m = patch_model("quacamfm", feat_dim=CHANNELS * GRID * GRID, feature_grid=GRID, time_repeats=4)
    first, last = toy_loss_drop(m)
    assert last < 0.7 * first, (first, last)
