"""Tests of the cell-correlation embedding (``ModelConfig.correlation=True``,
``models/correlation.py``): config validation, the correlations themselves (cosines of centred
cells, unchanged by a common change of appearance, permuted with the cells), the embedding
written out, frame permutation equivariance, the reference frame, cross-frame information,
computation once per sample, bf16, checkpoints, and that it does not change models without
it."""

from __future__ import annotations

import pytest
import torch
from tiny_run import untrained_run
from token_trunks import (
    METHODS,
    C,
    D,
    G,
    assert_equivariant_to_frames_1_to_n,
    assert_loss_reaches_every_parameter,
    forward_calls,
    net_inputs,
    sample_then_loss,
    trunk_model,
)

from quacamfm.configs.model import ModelConfig, field_help
from quacamfm.methods import CATALOG, load_checkpoint
from quacamfm.models.correlation import CellCorrelation, cell_correlation
from quacamfm.models.velocity import FrameTokenTransformer, reference_indicator

torch.set_num_threads(1)


def corr_model(method: str = "quacamfm", seed: int = 0, tokens: str = "frame", **kw):
    if tokens == "context":
        kw.setdefault("context_layers", 2)
    return trunk_model(tokens, method, seed, D, correlation=True, **kw)


# ---------------------------------------------------------------------------- config


def test_config_default_help_and_round_trip():
    assert ModelConfig().correlation is False
    assert "correlation" in field_help()["correlation"]
    c = ModelConfig(feature_grid=4, correlation=True)
    assert ModelConfig.from_dict(c.to_dict()) == c
    old = {k: v for k, v in ModelConfig().to_dict().items() if k != "correlation"}
    assert ModelConfig.from_dict(old) == ModelConfig()  # configs saved before the field
    ModelConfig(feature_grid=2, tokens="context", correlation=True)


@pytest.mark.parametrize("kw,match", [
    ({"feature_grid": 1, "correlation": True}, r"correlation=True needs .*feature_grid >= 2"),
    ({"feature_grid": 4, "tokens": "patch", "correlation": True}, "tokens='frame' or 'context'"),
    ({"feature_grid": 4, "correlation": 1}, "must be true or false"),
    ({"feature_grid": 4, "correlation": "yes"}, "must be true or false"),
])
def test_config_rejects_bad_correlation_settings(kw, match):
    with pytest.raises(ValueError, match=match):
        ModelConfig(**kw)


def test_feature_size_must_be_channels_times_cells():
    cfg = ModelConfig(feature_grid=4, correlation=True, d_model=32, num_heads=4, ffn_dim=64)
    with pytest.raises(ValueError, match=r"correlation=True.*feat_dim 50 is not divisible"):
        FrameTokenTransformer(50, 0, {"x": 1}, cfg, use_time=False)


# ---------------------------------------------------------------------------- correlations


def _cells(B=2, N=3, P=G * G, C_=C, seed=0):
    return torch.randn(B, N, P, C_, generator=torch.Generator().manual_seed(seed),
                       dtype=torch.float64)


def test_cell_correlation_is_the_cosine_of_centred_cells():
    cells = _cells()
    corr = cell_correlation(cells)
    P = G * G
    assert corr.shape == (2, 3, 3, P * P)
    b, i, j, p, q = 1, 2, 0, 5, 11
    u, v = cells[b, i, p] - cells[b, i, p].mean(), cells[b, j, q] - cells[b, j, q].mean()
    want = (u @ v) / (u.norm() * v.norm())
    torch.testing.assert_close(corr[b, i, j].reshape(P, P)[p, q], want)
    # a frame against itself: ones on the diagonal, a symmetric matrix, values in [-1, 1]
    self_ = corr[:, 1, 1].reshape(2, P, P)
    torch.testing.assert_close(torch.diagonal(self_, dim1=1, dim2=2), torch.ones(2, P,
                                                                                dtype=self_.dtype))
    torch.testing.assert_close(corr[:, 0, 2].reshape(2, P, P),
                               corr[:, 2, 0].reshape(2, P, P).transpose(1, 2))
    assert corr.abs().max() <= 1 + 1e-12
    assert torch.isfinite(cell_correlation(torch.zeros(1, 2, 4, 3))).all()  # constant cells
    with pytest.raises(ValueError, match=r"\(B, N, P, C\)"):
        cell_correlation(torch.zeros(2, 4, 3))


def test_cell_correlation_ignores_appearance_and_follows_correspondence():
    """A common rotation of the channel space (after centring: Q fixes the all-ones direction),
    per-cell gains and offsets leave the correlations unchanged; moving the cells of frame 2
    (a permutation) permutes the columns of c_02 accordingly."""
    cells = _cells()
    g = torch.Generator().manual_seed(3)
    # an orthogonal map of the channels that keeps the constant vector (so centring commutes)
    ones = torch.ones(C, 1, dtype=torch.float64) / C ** 0.5
    basis = torch.linalg.qr(torch.cat([ones, torch.randn(C, C - 1, generator=g,
                                                         dtype=torch.float64)], 1))[0]
    rot = torch.linalg.qr(torch.randn(C - 1, C - 1, generator=g, dtype=torch.float64))[0]
    Q = basis @ torch.block_diag(torch.eye(1, dtype=torch.float64), rot) @ basis.T
    gain = torch.rand(2, 3, G * G, 1, generator=g, dtype=torch.float64) + 0.5
    offset = torch.randn(2, 3, G * G, 1, generator=g, dtype=torch.float64)
    restyled = gain * (cells @ Q.T) + offset
    torch.testing.assert_close(cell_correlation(restyled), cell_correlation(cells))
    perm = torch.randperm(G * G, generator=g)
    moved = cells.clone()
    moved[:, 2] = cells[:, 2, perm]
    P = G * G
    a = cell_correlation(cells)[:, 0, 2].reshape(2, P, P)
    b = cell_correlation(moved)[:, 0, 2].reshape(2, P, P)
    torch.testing.assert_close(b, a[:, :, perm])


def test_embedding_written_out():
    net = corr_model(feature_standardize=True).net.eval()
    g = torch.Generator().manual_seed(0)
    net.set_feature_statistics(torch.randn(D, generator=g), torch.rand(D, generator=g) + 0.5)
    B, N = 2, 4
    feats = torch.randn(B, N, D, generator=g)
    z = (feats - net.feat_mean) / net.feat_std
    frame = net.feat_proj(torch.cat([net.feat_norm(z), reference_indicator(B, N, z)], -1))
    cells = z.reshape(B, N, C, G * G).transpose(-1, -2)  # channel-major feature -> cells
    corr = cell_correlation(cells)
    cc = net.correlation
    assert isinstance(cc, CellCorrelation)
    want = frame.clone()
    for i in range(N):
        want[:, i] += cc.ref_mlp(corr[:, i, 0])
        want[:, i] += sum(cc.pair_mlp(corr[:, i, j]) for j in range(N) if j != i) / (N - 1)
    with torch.no_grad():
        torch.testing.assert_close(net.frame_tokens(feats), want)
        one = net.frame_tokens(feats[:, :1])  # a single frame: no pair term
        torch.testing.assert_close(one, frame[:, :1] + cc.ref_mlp(corr[:, :1, 0]))


# ---------------------------------------------------------------------------- trunk


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("tokens", ["frame", "context"])
def test_shapes_gradients_and_sampling(method, tokens):
    m = corr_model(method, tokens=tokens)
    net = m.net
    B, N = 2, 3
    feats, pose, t = net_inputs(net, B, N)
    assert_loss_reaches_every_parameter(m, feats)
    s = m.sample(feats, 2, torch.Generator().manual_seed(2), steps=2)
    assert s.R_cam_from_world.shape == (B, 2, N, 3, 3) and torch.isfinite(s.t_cam_from_world).all()


@pytest.mark.parametrize("method", ["quacamfm", "posereg"])
def test_equivariant_to_permutations_of_frames_1_to_n(method):
    assert_equivariant_to_frames_1_to_n(corr_model(method).net.double().eval())


def test_frame_0_is_the_reference_and_frames_see_each_other():
    net = corr_model("posereg").net.double().eval()
    cc = net.correlation
    feats, _, _ = net_inputs(net, 1, 4, dtype=torch.float64)
    g = torch.Generator().manual_seed(5)

    def changed(frame: int) -> torch.Tensor:
        f = feats.clone()
        f[0, frame] += torch.randn(D, generator=g, dtype=torch.float64)
        return f

    swap = torch.tensor([2, 1, 0, 3])
    with torch.no_grad():
        emb = cc(feats)
        # not merely the swapped embedding: the new frame 0 is the reference
        assert (cc(feats[:, swap]) - emb[:, swap]).abs().amax() > 1e-3
        # frame 1's embedding moves with frame 3 (pair term) ...
        assert (cc(changed(3))[0, 1] - emb[0, 1]).abs().amax() > 1e-4
        # ... and, with the pair term switched off, with frame 0 (reference term) but not with
        # frame 3
        cc.pair_mlp[2].weight.zero_()
        cc.pair_mlp[2].bias.zero_()
        emb = cc(feats)
        assert (cc(changed(0))[0, 1] - emb[0, 1]).abs().amax() > 1e-4
        torch.testing.assert_close(cc(changed(3))[0, 1], emb[0, 1])


def test_computed_once_per_sample(monkeypatch):
    calls = forward_calls(monkeypatch, CellCorrelation)
    in_sampling, in_loss = sample_then_loss(corr_model("quacamfm").eval(), calls)
    assert in_sampling == [(2, 3, D)]  # once for the batch, not per step or hypothesis
    assert in_loss == [(2, 3, D)]  # not per time repeat


def test_under_bf16_autocast(monkeypatch):
    """The cosines stay float32 under bf16 autocast (only the MLPs and the trunk are lowered)."""
    import quacamfm.models.correlation as corr_mod

    seen = []
    orig = corr_mod.cell_correlation

    def spy(cells, *args, **kwargs):
        out = orig(cells, *args, **kwargs)
        seen.append(out.dtype)
        return out

    monkeypatch.setattr(corr_mod, "cell_correlation", spy)
    m = corr_model("quacamfm", feature_standardize=True)
    net = m.net
    feats, pose, t = net_inputs(net, 2, 4)
    with torch.no_grad():
        ref = net(feats, pose, t)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(feats, pose, t)
    assert seen == [torch.float32, torch.float32]
    for k in ref:
        assert out[k].dtype == torch.float32
        torch.testing.assert_close(out[k], ref[k], atol=0.05, rtol=0.05)


def test_models_without_it_are_unchanged():
    """correlation=False never builds the module, so it registers nothing and draws no random
    numbers: a seeded model's parameters are those of the same config before the field
    existed."""
    import quacamfm.models.velocity as velocity

    def refuse(*args, **kwargs):
        raise AssertionError("CellCorrelation built with correlation=False")

    with pytest.MonkeyPatch.context() as mp:  # never built, so it draws nothing
        mp.setattr(velocity, "CellCorrelation", refuse)
        plain = trunk_model("frame", "quacamfm", 0, D)
        trunk_model("context", "quacamfm", 0, D)
        trunk_model("patch", "quacamfm", 0, D)
    assert plain.net.correlation is None
    assert not any("correlation" in k for k in plain.state_dict())
    with_it = corr_model("quacamfm", 0)
    sd, sdc = plain.state_dict(), with_it.state_dict()
    extra = sorted(set(sdc) - set(sd))
    assert extra and all(k.startswith("net.correlation.") for k in extra)
    # parameters drawn before the correlation module are the same
    assert torch.equal(sd["net.feat_proj.weight"], sdc["net.feat_proj.weight"])


def test_checkpoint_round_trip(tmp_path):
    run = untrained_run(tmp_path / "run", feature_grid=2, correlation=True)
    model, cfg = load_checkpoint(run, build_backbone=False)
    assert cfg.model.correlation is True and isinstance(model.net.correlation, CellCorrelation)
    torch.manual_seed(0)
    fresh = CATALOG["quacamfm"].model(cfg.model, build_backbone=False).eval()
    assert model.state_dict().keys() == fresh.state_dict().keys()
    feats, pose, t = net_inputs(model.net, 1, 3)
    with torch.no_grad():
        a, b = model.net(feats, pose, t), fresh.net(feats, pose, t)
    for k in a:
        torch.testing.assert_close(a[k], b[k])


