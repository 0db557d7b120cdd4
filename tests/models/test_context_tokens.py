"""Tests of the context-token trunk (``ModelConfig.tokens="context"``): the frame trunk whose image
token also carries a patch-token context encoder run once per sample. Config validation, shapes
for all four methods, frame permutation equivariance, the reference frame, cross-frame context,
token reuse over repeats / hypotheses, bf16, checkpoints, a toy learning run."""

from __future__ import annotations

import pytest
import torch
from tiny_run import untrained_run
from token_trunks import (
    METHODS,
    D,
    G,
    assert_bf16_autocast_close,
    assert_checkpoint_predicts,
    assert_checkpoint_round_trip,
    assert_equivariant_to_frames_1_to_n,
    assert_frame_0_is_the_reference,
    assert_loss_reaches_every_parameter,
    assert_tokens_reused_over_repeats,
    forward_calls,
    net_inputs,
    sample_then_loss,
    trunk_cfg,
    trunk_model,
)
from toy_scene import CHANNELS, GRID, toy_loss_drop

from quacamfm.configs.model import ModelConfig, field_help
from quacamfm.models.patch_tokens import ContextEncoder, embed_patches
from quacamfm.models.velocity import FrameTokenTransformer, reference_indicator

torch.set_num_threads(1)


def ctx_cfg(method: str = "quacamfm", **kw) -> ModelConfig:
    return trunk_cfg("context", method, **kw)


def ctx_model(method: str = "quacamfm", seed: int = 0, feat_dim: int = D, **kw):
    return trunk_model("context", method, seed, feat_dim, **kw)


# ---------------------------------------------------------------------------- config


def test_config_field_default_help_and_round_trip():
    cfg = ModelConfig()
    assert cfg.context_layers == 4
    h = field_help()
    assert "context" in h["tokens"] and "context_layers" in h["tokens"]
    assert "frame-wise" in h["context_layers"] and "context" in h["patch_pool"]
    c = ModelConfig(feature_grid=4, tokens="context", patch_pool=2, context_layers=6)
    assert ModelConfig.from_dict(c.to_dict()) == c
    old = {k: v for k, v in ModelConfig().to_dict().items() if k != "context_layers"}
    assert ModelConfig.from_dict(old) == ModelConfig()
    ModelConfig(tokens="context", feature_grid=2, num_layers=1)  # the frame trunk may be 1 layer


@pytest.mark.parametrize("kw,match", [
    ({"tokens": "context", "feature_grid": 1}, r"tokens='context' needs feature_grid >= 2"),
    ({"tokens": "context", "feature_grid": 4, "context_layers": 1}, "context_layers >= 2"),
    ({"tokens": "context", "feature_grid": 4, "context_layers": 0}, "context_layers >= 2"),
    ({"tokens": "context", "feature_grid": 4, "context_layers": 2.0}, "must be an integer"),
    ({"tokens": "context", "feature_grid": 4, "context_layers": True}, "must be an integer"),
    ({"tokens": "context", "feature_grid": 4, "patch_pool": 3}, r"patch_pool \(3\) must divide"),
    ({"tokens": "frame", "context_layers": 2}, r"context_layers \(2\) applies only to "
                                               r"tokens='context'"),
    ({"tokens": "patch", "feature_grid": 4, "context_layers": 6}, "applies only to"),
    ({"tokens": "frame", "patch_pool": 2, "feature_grid": 4}, "'patch' or 'context'"),
])
def test_config_rejects_bad_context_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kw)


def test_feature_size_must_be_channels_times_cells():
    with pytest.raises(ValueError, match=r"tokens='context'.*feat_dim 50 is not divisible"):
        FrameTokenTransformer(50, 0, {"x": 1}, ctx_cfg(), use_time=False)


# ---------------------------------------------------------------------------- shapes


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("B,N", [(1, 1), (2, 1), (1, 4), (3, 5)])
def test_context_shapes_loss_and_sampling(method, B, N):
    m = ctx_model(method)
    net = m.net
    assert net.tokens == "context" and net.num_patches == G * G
    assert len(net.context.blocks) == 2 and len(net.encoder.layers) == 2
    feats, pose, t = net_inputs(net, B, N)
    tok = net.frame_tokens(feats)
    assert tok.shape == (B, N, 32)  # like frame mode: the patches never reach forward_tokens
    out = net.forward_tokens(tok, pose, t)
    assert set(out) == set(net.out_dims)
    for name, v in out.items():
        assert v.shape == (B, N, net.out_dims[name]) and v.dtype == torch.float32
        assert torch.isfinite(v).all()
    assert_loss_reaches_every_parameter(m, feats)
    s = m.sample(feats, 3, torch.Generator().manual_seed(2), steps=2)
    assert s.R_cam_from_world.shape == (B, 3, N, 3, 3) and s.t_cam_from_world.shape == (B, 3, N, 3)
    eye = torch.eye(3).expand(B, 3, 3, 3)
    torch.testing.assert_close(s.R_cam_from_world[:, :, 0], eye, atol=1e-5, rtol=0)


@pytest.mark.parametrize("pool,P", [(0, 16), (2, 4), (1, 1)])
def test_frame_tokens_are_the_frame_token_plus_the_context(pool, P):
    net = ctx_model(patch_pool=pool, feature_standardize=True).net.eval()
    g = torch.Generator().manual_seed(0)
    net.set_feature_statistics(torch.randn(D, generator=g), torch.rand(D, generator=g) + 0.5)
    B, N = 2, 3
    feats = torch.randn(B, N, D, generator=g)
    ctx = net.context
    assert isinstance(ctx, ContextEncoder) and ctx.num_patches == P
    z = (feats - net.feat_mean) / net.feat_std
    frame = net.feat_proj(torch.cat([net.feat_norm(z), reference_indicator(B, N, z)], -1))
    # the context written out: summary token first, then the patch tokens of the patch trunk
    patches = embed_patches(ctx, ctx.patches.cells(z))
    summ = ctx.summary_embed + reference_indicator(1, N, z)[0] * ctx.ref_embed
    x = torch.cat([summ.expand(B, N, -1)[:, :, None], patches], 2)
    T, d = P + 1, 32
    for i, layer in enumerate(ctx.blocks):
        x = layer(x.reshape(B * N, T, d) if i % 2 == 0 else x.reshape(B, N * T, d))
    want = frame + ctx.out_proj(ctx.norm(x.reshape(B, N, T, d)[:, :, 0]))
    with torch.no_grad():
        torch.testing.assert_close(net.frame_tokens(feats), want)


# ---------------------------------------------------------------------------- symmetry


@pytest.mark.parametrize("method", ["quacamfm", "posereg"])
@pytest.mark.parametrize("pool", [0, 2])
def test_equivariant_to_permutations_of_frames_1_to_n(method, pool):
    assert_equivariant_to_frames_1_to_n(ctx_model(method, patch_pool=pool).net.double().eval())


@pytest.mark.parametrize("method", ["quacamfm", "posereg"])
def test_frame_0_is_the_reference(method):
    net = ctx_model(method).net.double().eval()
    feats, swap = assert_frame_0_is_the_reference(net)
    with torch.no_grad():
        ctx, ctxs = net.context(feats), net.context(feats[:, swap])
    assert (ctxs - ctx[:, swap]).abs().amax() > 1e-3  # the context itself flags frame 0


def test_frames_see_each_other_through_the_context():
    """posereg has no pose input; its frame-trunk attention alone would also mix frames, so the
    context encoder is checked on its own as well."""
    net = ctx_model("posereg").net.eval()
    feats, _, _ = net_inputs(net, 1, 3)
    feats2 = feats.clone()
    feats2[0, 2] += torch.randn(D, generator=torch.Generator().manual_seed(5))  # frame 2 only
    with torch.no_grad():
        a, b = net(feats)["rot"], net(feats2)["rot"]
        ca, cb = net.context(feats), net.context(feats2)
    assert (a[0, 1] - b[0, 1]).abs().amax() > 1e-4  # frame 1's output moves
    assert (ca[0, 1] - cb[0, 1]).abs().amax() > 1e-4  # ... and so does its context


def test_the_context_is_not_the_frame_trunk():
    """Frame mode with the same seed and the context encoder removed gives other tokens: the
    context does contribute."""
    net = ctx_model("posereg").net.eval()
    feats, _, _ = net_inputs(net, 2, 3)
    with torch.no_grad():
        frame_only = net.feat_proj(torch.cat([net.feat_norm(feats),
                                              reference_indicator(2, 3, feats)], -1))
        assert (net.frame_tokens(feats) - frame_only).abs().amax() > 1e-2


# ---------------------------------------------------------------------------- reuse, bf16


@pytest.mark.parametrize("method", ["quacamfm", "diffusion"])
def test_context_tokens_reused_over_repeats_and_hypotheses(method):
    assert_tokens_reused_over_repeats(ctx_model(method).eval(), (6, 3, 32))


@pytest.mark.parametrize("method", ["quacamfm", "diffusion"])
def test_sampling_runs_the_context_encoder_once(method, monkeypatch):
    calls = forward_calls(monkeypatch, ContextEncoder)
    in_sampling, in_loss = sample_then_loss(ctx_model(method).eval(), calls)
    assert in_sampling == [(2, 3, D)]  # once for the batch, not per step or hypothesis
    assert in_loss == [(2, 3, D)]  # once, not per time repeat


def test_context_trunk_under_bf16_autocast():
    assert_bf16_autocast_close(ctx_model("quacamfm", feature_standardize=True), sample=True)


# ---------------------------------------------------------------------------- checkpoints


def test_context_checkpoint_round_trip(tmp_path):
    run = untrained_run(tmp_path / "run", tokens="context", feature_grid=2, context_layers=2,
                        patch_pool=1)
    model, sd = assert_checkpoint_round_trip(run, "context", patch_pool=1, context_layers=2)
    assert model.net.num_patches == 1
    assert any(k.startswith("net.context.blocks.1.") for k in sd)


@pytest.mark.parametrize("method", ["quacamfm", "posereg", "diffusion"])
def test_context_checkpoint_predicts(method, tmp_path):
    run = untrained_run(tmp_path / method, tokens="context", feature_grid=2, context_layers=2,
                        method=method)
    assert_checkpoint_predicts(run, method)


# ---------------------------------------------------------------------------- learning


def test_context_trunk_learns_a_toy_scene():
    """Like tests/models/test_models_learn.py, with context tokens: features that encode the
    cameras (a random linear map of the pose) on a 2 x 2 grid of 6 channels; the loss falls."""
    m = ctx_model("quacamfm", feat_dim=CHANNELS * GRID * GRID, feature_grid=GRID, time_repeats=4)
    first, last = toy_loss_drop(m)
    assert last < 0.7 * first, (first, last)
