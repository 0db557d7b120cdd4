"""Tests of quacamfm.models.backbones.wrapper: multi-scale, grid, frozen, input checks."""

from __future__ import annotations

import pytest
import torch

from quacamfm.models.backbones import build_backbone


def test_multiscale_is_mean_of_single_scales(lite0, synthetic_images):
    x = synthetic_images(1, 96, seed=1)
    singles = [build_backbone("efficientnet_lite0", scales=(s,))(x) for s in (1.0, 0.5, 1 / 3)]
    multi = lite0(x)
    assert not torch.allclose(multi, singles[0], atol=1e-3)
    torch.testing.assert_close(multi, sum(singles) / 3, rtol=1e-5, atol=1e-6)


def test_grid2_equals_quadrant_means(synthetic_images):
    bb = build_backbone("tiny_cnn", grid=2, scales=(1.0,))
    x = synthetic_images(3, 64)
    with torch.no_grad():
        fmap = bb.trunk((x - bb.mean) / bb.std)  # (3, 32, 4, 4)
    assert fmap.shape == (3, 32, 4, 4)
    quads = fmap.reshape(3, 32, 2, 2, 2, 2).mean(dim=(3, 5))  # (B, C, gy, gx)
    torch.testing.assert_close(bb(x), quads.reshape(3, -1), rtol=0, atol=1e-6)
    g1 = build_backbone("tiny_cnn", grid=1, scales=(1.0,))(x)
    torch.testing.assert_close(g1, fmap.mean(dim=(2, 3)), rtol=0, atol=1e-6)


def test_tiny_cnn_seeded(synthetic_images):
    x = synthetic_images(1, 64)
    a = build_backbone("tiny_cnn", seed=0)(x)
    b = build_backbone("tiny_cnn", seed=0)(x)
    c = build_backbone("tiny_cnn", seed=1)(x)
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_frozen_stays_eval_and_has_no_trainable_params(synthetic_images):
    bb = build_backbone("tiny_cnn")
    parent = torch.nn.Sequential(bb, torch.nn.Linear(bb.feat_dim, 2))
    parent.train()
    assert not bb.training and all(not m.training for m in bb.modules())
    assert parent[1].training
    assert sum(p.numel() for p in bb.parameters() if p.requires_grad) == 0
    out = parent(synthetic_images(2, 64))
    out.sum().backward()
    assert all(p.grad is None for p in bb.parameters())
    assert parent[1].weight.grad is not None


def test_frozen_lite0_bn_stats_unchanged_under_parent_train(lite0, synthetic_images):
    before = lite0.trunk.model.bn1.running_mean.clone()
    lite0.train()
    lite0(synthetic_images(2, 64))
    assert not lite0.training
    assert torch.equal(before, lite0.trunk.model.bn1.running_mean)


def test_unfrozen_fine_tunes(synthetic_images):
    bb = build_backbone("tiny_cnn", frozen=False)
    bb.train()
    assert bb.training and all(p.requires_grad for p in bb.parameters())
    bb(synthetic_images(2, 64)).sum().backward()
    assert all(p.grad is not None for p in bb.parameters())


def test_bad_input_raises():
    bb = build_backbone("tiny_cnn")
    with pytest.raises(ValueError, match="shape"):
        bb(torch.rand(3, 64, 64))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        bb(torch.rand(1, 3, 64, 64) * 255)
    with pytest.raises(ValueError, match="grid"):
        build_backbone("tiny_cnn", grid=0)
    with pytest.raises(ValueError, match="scales"):
        build_backbone("tiny_cnn", scales=())
