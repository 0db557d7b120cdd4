"""Tests of quacamfm.models.backbones.efficientnet (embedded weights; synthetic images)."""

from __future__ import annotations

import pytest
import timm
import torch
import torch.nn.functional as F

from quacamfm.models.backbones import (
    build_backbone,
    embedded_efficientnet_lite0_path,
    load_state_dict_file,
    map_efficientnet_lite0_state_dict,
)


def test_embedded_lite0_maps_296_tensors_strictly():
    raw = load_state_dict_file(embedded_efficientnet_lite0_path())
    model = timm.create_model("efficientnet_lite0", pretrained=False)
    own = model.state_dict()
    mapped = map_efficientnet_lite0_state_dict(raw, own)
    assert len(raw) == 296 and len(mapped) == 296 and set(mapped) == set(own)
    for (rk, rv), (tk, tv) in zip(raw.items(), own.items(), strict=True):
        assert rv.shape == tv.shape, (rk, tk)
        assert torch.equal(mapped[tk], rv)
    res = model.load_state_dict(mapped, strict=True)
    assert not res.missing_keys and not res.unexpected_keys
    # Spot checks of the correspondence by name (independent of the ordering argument).
    assert torch.equal(model.conv_stem.weight, raw["_conv_stem.weight"])
    assert torch.equal(model.bn1.running_var, raw["_bn0.running_var"])
    assert torch.equal(model.blocks[0][0].conv_dw.weight, raw["_blocks.0._depthwise_conv.weight"])
    assert torch.equal(model.conv_head.weight, raw["_conv_head.weight"])
    assert torch.equal(model.classifier.weight, raw["_fc.weight"])
    assert torch.equal(model.classifier.bias, raw["_fc.bias"])


def test_lite0_mapping_rejects_shape_mismatch():
    raw = load_state_dict_file(embedded_efficientnet_lite0_path())
    own = timm.create_model("efficientnet_lite0", pretrained=False).state_dict()
    raw = dict(raw)
    raw["_fc.weight"] = raw["_fc.weight"][:10]
    with pytest.raises(ValueError, match="_fc.weight"):
        map_efficientnet_lite0_state_dict(raw, own, "bad.pth")


def test_lite0_forward_matches_timm_reference(lite0, synthetic_images):
    """Single scale, grid 1: the mean-pooled timm feature map of (x - 0.5) / 0.5."""
    bb = build_backbone("efficientnet_lite0", scales=(1.0,))
    ref_model = timm.create_model("efficientnet_lite0", pretrained=False)
    raw = load_state_dict_file(embedded_efficientnet_lite0_path())
    ref_model.load_state_dict(map_efficientnet_lite0_state_dict(raw, ref_model.state_dict()))
    ref_model.eval()
    x = synthetic_images(2, 96)
    with torch.no_grad():
        ref = ref_model.forward_features((x - 0.5) / 0.5).mean(dim=(2, 3))
    torch.testing.assert_close(bb(x), ref, rtol=1e-5, atol=1e-5)
    assert bb.weights_id.startswith("embedded:")


@pytest.mark.parametrize("block", [0, 2, 4, 6])
def test_lite0_block_layer_is_timm_intermediate_map(block, synthetic_images):
    """layer='block<i>': the grid-pooled output of timm's blocks[i] (from a hook on the full
    forward of an independently built reference), and it says so in its config."""
    bb = build_backbone("efficientnet_lite0", scales=(1.0,), grid=4, layer=f"block{block}")
    ref_model = timm.create_model("efficientnet_lite0", pretrained=False)
    raw = load_state_dict_file(embedded_efficientnet_lite0_path())
    ref_model.load_state_dict(map_efficientnet_lite0_state_dict(raw, ref_model.state_dict()))
    ref_model.eval()
    seen = {}
    ref_model.blocks[block].register_forward_hook(lambda m, i, o: seen.__setitem__("map", o))
    x = synthetic_images(2, 96)
    with torch.no_grad():
        ref_model.forward_features((x - 0.5) / 0.5)
    ref = F.adaptive_avg_pool2d(seen["map"], 4).flatten(1)
    assert bb.feat_dim == ref.shape[1] == 16 * seen["map"].shape[1]
    torch.testing.assert_close(bb(x), ref, rtol=1e-5, atol=1e-5)
    assert bb.config()["layer"] == f"block{block}"
    assert "layer" not in build_backbone("efficientnet_lite0").config()  # final map: unchanged


def test_lite0_bad_layer_is_named():
    with pytest.raises(ValueError, match="block9"):
        build_backbone("efficientnet_lite0", layer="block9")
    with pytest.raises(ValueError, match="layer"):
        build_backbone("tiny_cnn", weights="random", layer="block1")


def test_lite0_forward_shapes_grid1_grid2(lite0, synthetic_images):
    x = synthetic_images(2, 96)
    f1 = lite0(x)
    assert f1.shape == (2, 1280) and lite0.feat_dim == 1280
    assert torch.isfinite(f1).all()
    assert torch.equal(f1, lite0(x))  # deterministic
    bb2 = build_backbone("efficientnet_lite0", grid=2)
    f2 = bb2(x)
    assert bb2.feat_dim == 4 * 1280 and f2.shape == (2, 5120)
    assert torch.isfinite(f2).all()
    # The 2x2 cells average (approximately: multi-scale maps of odd size overlap) to ~global.
    assert not torch.allclose(f2.view(2, 1280, 4)[..., 0], f2.view(2, 1280, 4)[..., 3])
