"""Tests of quacamfm.models.backbones.dino (random weights, synthetic images, no downloads)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from quacamfm.models.backbones import build_backbone


@pytest.fixture(scope="module")
def vit_source():
    return build_backbone("dino_vits16", weights="random", seed=3, scales=(1.0, 0.5))


def _dino_formats(sd):
    """Official DINO release format, a teacher/backbone. checkpoint, a student/module. one."""
    plain = dict(sd)
    head = {"head.mlp.0.weight": torch.zeros(4, 384), "head.last_layer.weight_g": torch.ones(1)}
    teacher = {"teacher": {**{f"backbone.{k}": v for k, v in sd.items()}, **head}, "epoch": 3}
    student = {"student": {f"module.backbone.{k}": v for k, v in sd.items()}}
    return {"plain": plain, "teacher": teacher, "student": student}


@pytest.mark.parametrize("fmt", ["plain", "teacher", "student"])
def test_dino_vit_key_mapping_round_trip(tmp_path, vit_source, fmt, synthetic_images):
    src_sd = vit_source.trunk.state_dict()
    assert "cls_token" in src_sd and "blocks.0.norm1.weight" in src_sd
    path = tmp_path / "dino_deitsmall16_pretrain.pth"
    torch.save(_dino_formats(src_sd)[fmt], path)
    bb = build_backbone("dino_vits16", weights=path, scales=(1.0, 0.5))
    loaded = bb.trunk.state_dict()
    assert set(loaded) == set(src_sd)
    assert all(torch.equal(loaded[k], src_sd[k]) for k in src_sd)
    x = synthetic_images(2, 64)
    assert torch.equal(bb(x), vit_source(x))
    assert bb.feat_dim == 384 and bb.weights_id.startswith("file:")


def test_dino_vit_feature_is_cls_token(vit_source, synthetic_images):
    bb = build_backbone("dino_vits16", weights="random", seed=3, scales=(1.0,))
    x = synthetic_images(1, 64)
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    with torch.no_grad():
        tokens = bb.trunk.forward_features((x - mean) / std)
    assert tokens.shape == (1, 1 + 16, 384)  # 64 px -> 4x4 patches (pos-embed interpolated)
    torch.testing.assert_close(bb(x), tokens[:, 0], rtol=0, atol=1e-6)
    bb2 = build_backbone("dino_vits16", weights="random", seed=3, scales=(1.0,), grid=2)
    grid = tokens[:, 1:].reshape(1, 4, 4, 384).permute(0, 3, 1, 2)
    ref = F.adaptive_avg_pool2d(grid, 2).flatten(1)
    torch.testing.assert_close(bb2(x), ref, rtol=0, atol=1e-6)


def test_dino_vit_rejects_foreign_file(tmp_path):
    path = tmp_path / "wrong.pth"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, path)
    with pytest.raises(ValueError, match="wrong.pth"):
        build_backbone("dino_vits16", weights=path)
