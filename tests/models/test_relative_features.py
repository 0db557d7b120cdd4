"""Relative features (``ModelConfig.feature_relative=True``): the frame token sees each frame's
feature minus the sample's mean, at one scale per sample. Config validation, the map itself
(blind to what all frames share and to a common scale, zeros for one frame), the trunk (shapes,
gradients, sampling, permutation equivariance), that models without it are unchanged, and
checkpoints."""

from __future__ import annotations

import pytest
import torch
from tiny_run import untrained_run
from token_trunks import (
    METHODS,
    D,
    assert_equivariant_to_frames_1_to_n,
    assert_loss_reaches_every_parameter,
    net_inputs,
    trunk_model,
)

from quacamfm.configs.model import ModelConfig
from quacamfm.methods import CATALOG, load_checkpoint
from quacamfm.models.velocity import relative_features

torch.set_num_threads(1)


def rel_model(method: str = "quacamfm", seed: int = 0, tokens: str = "frame"):
    return trunk_model(tokens, method, seed, D, feature_relative=True)


def test_config_default_round_trip_and_refusals():
    assert ModelConfig().feature_relative is False
    c = ModelConfig(feature_relative=True)
    assert ModelConfig.from_dict(c.to_dict()) == c
    old = {k: v for k, v in ModelConfig().to_dict().items() if k != "feature_relative"}
    assert ModelConfig.from_dict(old) == ModelConfig()  # configs saved before the field
    with pytest.raises(ValueError, match="feature_relative=True needs tokens='frame'"):
        ModelConfig(feature_relative=True, tokens="patch", feature_grid=2)
    with pytest.raises(ValueError, match="feature_relative must be true or false"):
        ModelConfig(feature_relative="yes")


def test_relative_features_keep_only_what_differs():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(2, 5, 7, generator=g, dtype=torch.float64)
    r = relative_features(z)
    torch.testing.assert_close(r.mean(dim=1), torch.zeros(2, 7, dtype=torch.float64))
    torch.testing.assert_close(r.pow(2).mean(dim=(1, 2)), torch.ones(2, dtype=torch.float64))
    shared = torch.randn(2, 1, 7, generator=g, dtype=torch.float64)
    torch.testing.assert_close(relative_features(3.0 * z + shared), r)  # common offset, scale
    # one scale per sample: a frame that differs twice as much keeps twice the input
    z2 = torch.zeros(1, 3, 2, dtype=torch.float64)
    z2[0, 1, 0], z2[0, 2, 0] = 1.0, 2.0
    r2 = relative_features(z2)
    assert abs(float(r2[0, 2, 0] - r2[0, 0, 0]) / float(r2[0, 1, 0] - r2[0, 0, 0]) - 2) < 1e-12
    assert torch.equal(relative_features(z[:, :1]), torch.zeros(2, 1, 7, dtype=torch.float64))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("tokens", ["frame", "context"])
def test_shapes_gradients_and_sampling(method, tokens):
    m = rel_model(method, tokens=tokens)
    feats, _, _ = net_inputs(m.net, 2, 3)
    assert_loss_reaches_every_parameter(m, feats)
    s = m.sample(feats, 2, torch.Generator().manual_seed(2), steps=2)
    assert s.R_cam_from_world.shape == (2, 2, 3, 3, 3) and torch.isfinite(s.t_cam_from_world).all()


def test_equivariant_and_blind_to_what_the_frames_share():
    net = rel_model("posereg").net.double().eval()
    assert_equivariant_to_frames_1_to_n(net)
    feats, _, _ = net_inputs(net, 1, 4, dtype=torch.float64)
    shared = torch.randn(1, 1, feats.shape[-1], generator=torch.Generator().manual_seed(3),
                         dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(net.frame_tokens(feats + shared), net.frame_tokens(feats))
        plain = trunk_model("frame", "posereg", 0, D).net.double().eval()
        assert not torch.allclose(plain.frame_tokens(feats + shared), plain.frame_tokens(feats))


def test_models_without_it_are_unchanged():
    plain, rel = trunk_model("frame", "quacamfm", 0, D), rel_model("quacamfm", 0)
    sd, sdr = plain.state_dict(), rel.state_dict()
    assert set(sd) - set(sdr) == {"net.feat_norm.weight", "net.feat_norm.bias"}
    assert set(sdr) <= set(sd)
    for k in sdr:  # the same draws: LayerNorm draws no random numbers
        assert torch.equal(sd[k], sdr[k]), k


def test_checkpoint_round_trip(tmp_path):
    run = untrained_run(tmp_path / "run", feature_relative=True)
    model, cfg = load_checkpoint(run, build_backbone=False)
    assert cfg.model.feature_relative is True and model.net.relative
    torch.manual_seed(0)
    fresh = CATALOG["quacamfm"].model(cfg.model, build_backbone=False).eval()
    assert model.state_dict().keys() == fresh.state_dict().keys()
