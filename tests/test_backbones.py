"""Tests of quacamfm.models.backbones (synthetic images only, no downloads)."""

from __future__ import annotations

import pytest
import timm
import torch
import torch.nn.functional as F
import torchvision

from quacamfm.models.backbones import (
    BACKBONES,
    build_backbone,
    embedded_efficientnet_lite0_path,
    load_state_dict_file,
    map_efficientnet_lite0_state_dict,
)

torch.set_num_threads(1)


def synthetic_images(b: int, s: int, seed: int = 0) -> torch.Tensor:
    """Smooth deterministic pattern plus seeded noise, in [0, 1], (B, 3, S, S)."""
    g = torch.Generator().manual_seed(seed)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, s), torch.linspace(0, 1, s), indexing="ij")
    base = torch.stack([xx, yy, 0.5 + 0.5 * torch.sin(6.0 * (xx + yy))])
    imgs = base.expand(b, 3, s, s) * 0.7 + 0.3 * torch.rand(b, 3, s, s, generator=g)
    return imgs.clamp(0, 1)


@pytest.fixture(scope="module")
def lite0():
    return build_backbone("efficientnet_lite0")


def test_registry_names():
    assert set(BACKBONES) >= {
        "efficientnet_lite0",
        "dino_vits16",
        "resnet50",
        "resnet50_dino",
        "tiny_cnn",
    }
    with pytest.raises(ValueError, match="no_such_net"):
        build_backbone("no_such_net")


# ----------------------------------------------------------------------------- EfficientNet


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


def test_lite0_forward_matches_timm_reference(lite0):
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
def test_lite0_block_layer_is_timm_intermediate_map(block):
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


def test_lite0_forward_shapes_grid1_grid2(lite0):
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


def test_multiscale_is_mean_of_single_scales(lite0):
    x = synthetic_images(1, 96, seed=1)
    singles = [build_backbone("efficientnet_lite0", scales=(s,))(x) for s in (1.0, 0.5, 1 / 3)]
    multi = lite0(x)
    assert not torch.allclose(multi, singles[0], atol=1e-3)
    torch.testing.assert_close(multi, sum(singles) / 3, rtol=1e-5, atol=1e-6)


# ----------------------------------------------------------------------------- grid, frozen


def test_grid2_equals_quadrant_means():
    bb = build_backbone("tiny_cnn", grid=2, scales=(1.0,))
    x = synthetic_images(3, 64)
    with torch.no_grad():
        fmap = bb.trunk((x - bb.mean) / bb.std)  # (3, 32, 4, 4)
    assert fmap.shape == (3, 32, 4, 4)
    quads = fmap.reshape(3, 32, 2, 2, 2, 2).mean(dim=(3, 5))  # (B, C, gy, gx)
    torch.testing.assert_close(bb(x), quads.reshape(3, -1), rtol=0, atol=1e-6)
    g1 = build_backbone("tiny_cnn", grid=1, scales=(1.0,))(x)
    torch.testing.assert_close(g1, fmap.mean(dim=(2, 3)), rtol=0, atol=1e-6)


def test_tiny_cnn_seeded():
    x = synthetic_images(1, 64)
    a = build_backbone("tiny_cnn", seed=0)(x)
    b = build_backbone("tiny_cnn", seed=0)(x)
    c = build_backbone("tiny_cnn", seed=1)(x)
    assert torch.equal(a, b) and not torch.allclose(a, c)


def test_frozen_stays_eval_and_has_no_trainable_params():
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


def test_frozen_lite0_bn_stats_unchanged_under_parent_train(lite0):
    before = lite0.trunk.model.bn1.running_mean.clone()
    lite0.train()
    lite0(synthetic_images(2, 64))
    assert not lite0.training
    assert torch.equal(before, lite0.trunk.model.bn1.running_mean)


def test_unfrozen_fine_tunes():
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


# ----------------------------------------------------------------------------- DINO ViT-S/16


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
def test_dino_vit_key_mapping_round_trip(tmp_path, vit_source, fmt):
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


def test_dino_vit_feature_is_cls_token(vit_source):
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


# ----------------------------------------------------------------------------- ResNet-50


@pytest.fixture(scope="module")
def resnet_source():
    torch.manual_seed(5)
    model = torchvision.models.resnet50(weights=None)
    # Non-trivial BN statistics so a mapping error would show in the outputs.
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    return model.eval()


def _resnet_reference(model, x):
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    trunk = torch.nn.Sequential(*list(model.children())[:-2])  # up to layer4
    with torch.no_grad():
        return trunk((x - mean) / std).mean(dim=(2, 3))


@pytest.mark.parametrize(
    "name,fmt",
    [("resnet50", "torchvision"), ("resnet50_dino", "dino"), ("resnet50_dino", "teacher")],
)
def test_resnet_key_mapping_round_trip(tmp_path, resnet_source, name, fmt):
    sd = resnet_source.state_dict()
    if fmt == "torchvision":
        obj = sd  # with fc.weight / fc.bias
    elif fmt == "dino":
        obj = {k: v for k, v in sd.items() if not k.startswith("fc.")}
    else:
        obj = {"teacher": {f"module.backbone.{k}": v for k, v in sd.items() if "fc." not in k}}
    path = tmp_path / f"{name}_{fmt}.pth"
    torch.save(obj, path)
    bb = build_backbone(name, weights=path, scales=(1.0,))
    x = synthetic_images(1, 64)
    assert bb.feat_dim == 2048
    torch.testing.assert_close(bb(x), _resnet_reference(resnet_source, x), rtol=1e-5, atol=1e-5)


# ----------------------------------------------------------------------------- missing files


@pytest.mark.parametrize("name", ["dino_vits16", "resnet50", "resnet50_dino", "efficientnet_lite0"])
def test_missing_weights_file_names_it(tmp_path, name):
    missing = tmp_path / "no_such_weights.pth"
    with pytest.raises(FileNotFoundError, match="no_such_weights.pth"):
        build_backbone(name, weights=missing)


@pytest.mark.parametrize(
    "name,fname",
    [("dino_vits16", "dino_deitsmall16_pretrain.pth"), ("resnet50_dino", "dino_resnet50_pretrain")],
)
def test_default_weights_not_found_names_file(tmp_path, monkeypatch, name, fname):
    monkeypatch.setenv("QUACAMFM_WEIGHTS_DIR", str(tmp_path / "w"))
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    with pytest.raises(FileNotFoundError, match=fname):
        build_backbone(name)


def test_default_weights_found_in_weights_dir(tmp_path, monkeypatch, resnet_source):
    wdir = tmp_path / "w"
    wdir.mkdir()
    sd = {k: v for k, v in resnet_source.state_dict().items() if not k.startswith("fc.")}
    torch.save(sd, wdir / "dino_resnet50_pretrain.pth")
    monkeypatch.setenv("QUACAMFM_WEIGHTS_DIR", str(wdir))
    bb = build_backbone("resnet50_dino", scales=(1.0,))
    x = synthetic_images(1, 64)
    torch.testing.assert_close(bb(x), _resnet_reference(resnet_source, x), rtol=1e-5, atol=1e-5)
