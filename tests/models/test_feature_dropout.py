"""Tests of ``ModelConfig.feature_dropout``: off by default and then the very model without it
(modules, state dict, outputs); on, it acts in training mode only, its draws come from the
caller's seed, the focal channels are never dropped, every catalog method trains with it, and a
saved run loads for evaluation with no mask drawn."""

from __future__ import annotations

import pytest
import torch
from tiny_run import untrained_run
from token_trunks import METHODS, net_inputs, random_targets, trunk_model

from quacamfm.configs.model import ModelConfig
from quacamfm.methods import load_checkpoint

torch.set_num_threads(1)
TRUNKS = ["frame", "patch", "context"]


def test_config_default_off_round_trip_and_range():
    assert ModelConfig().feature_dropout == 0.0
    cfg = ModelConfig.from_dict(ModelConfig(feature_dropout=0.25).to_dict())
    assert cfg.feature_dropout == 0.25
    for bad in (-0.1, 1.0, 1.5):
        with pytest.raises(ValueError, match="feature_dropout must be in"):
            ModelConfig(feature_dropout=bad)


@pytest.mark.parametrize("trunk", TRUNKS)
def test_off_is_the_model_without_the_option(trunk):
    net = trunk_model(trunk, feature_dropout=0.0).net
    assert net.feat_drop is None
    on = trunk_model(trunk, feature_dropout=0.3).net
    # same seed, same weights: the option adds no parameter and draws nothing at build time
    ref, got = net.state_dict(), on.state_dict()
    assert ref.keys() == got.keys()
    assert all(torch.equal(ref[k], got[k]) for k in ref)


@pytest.mark.parametrize("trunk", TRUNKS)
def test_acts_in_training_mode_only_and_is_seeded_by_the_caller(trunk):
    base = trunk_model(trunk).net
    net = trunk_model(trunk, feature_dropout=0.5).net
    feats, pose, t = net_inputs(net, 2, 5)
    base.eval()
    net.eval()
    with torch.no_grad():
        want = base(feats, pose, t)
        got = net(feats, pose, t)
    for k in want:  # eval mode: the identity
        torch.testing.assert_close(got[k], want[k], rtol=0, atol=0)
    net.train()
    outs = []
    for seed in (1, 2, 1):
        torch.manual_seed(seed)
        with torch.no_grad():
            outs.append(net(feats, pose, t))
    for k in want:
        assert not torch.allclose(outs[0][k], want[k])  # training mode drops channels
        assert not torch.allclose(outs[0][k], outs[1][k])  # other seed, other mask
        torch.testing.assert_close(outs[2][k], outs[0][k], rtol=0, atol=0)  # same seed


def test_the_focal_channels_are_never_dropped():
    # image features of zero are unchanged by any dropout mask; with the focal channels kept,
    # training mode then gives exactly the eval-mode output
    net = trunk_model("frame", feature_dropout=0.9, focal_input=True).net
    _, pose, t = net_inputs(net, 2, 4)
    assert net.in_dim == net.feat_dim + 2
    feats = torch.zeros(2, 4, net.in_dim)
    feats[..., net.feat_dim:] = torch.rand(2, 4, 2) + 0.5  # log focal, all non-zero
    with torch.no_grad():
        want = net.eval()(feats, pose, t)
        torch.manual_seed(0)
        got = net.train()(feats, pose, t)
    for k in want:
        torch.testing.assert_close(got[k], want[k])


@pytest.mark.parametrize("method", METHODS)
def test_every_method_trains_with_it(method):
    model = trunk_model("frame", method, feature_dropout=0.25)
    model.train()
    B, N = 2, 4
    R, tr = random_targets(B, N)
    batch = {"features": torch.randn(B, N, model.net.feat_dim), "R_cam_from_world": R,
             "t_cam_from_world": tr}
    loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss)
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert any(g is not None and g.abs().sum() > 0 for g in grads)


def test_a_saved_run_loads_with_the_option_and_samples_deterministically(tmp_path):
    run = untrained_run(tmp_path / "run", feature_dropout=0.25)
    model, cfg = load_checkpoint(run, build_backbone=False)
    assert cfg.model.feature_dropout == 0.25
    assert model.net.feat_drop is not None and not model.net.training
    feats, pose, t = net_inputs(model.net, 1, 3)
    with torch.no_grad():
        torch.manual_seed(1)
        a = model.net(feats, pose, t)
        torch.manual_seed(2)
        b = model.net(feats, pose, t)
    for k in a:  # loaded for evaluation: no mask is drawn
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
