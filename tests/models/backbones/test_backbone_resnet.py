"""Tests of quacamfm.models.backbones.resnet (ImageNet and DINO formats, synthetic images)."""

from __future__ import annotations

import pytest
import torch
import torchvision

from quacamfm.models.backbones import build_backbone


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
def test_resnet_key_mapping_round_trip(tmp_path, resnet_source, name, fmt, synthetic_images):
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


def test_default_weights_found_in_weights_dir(
    tmp_path, monkeypatch, resnet_source, synthetic_images
):
    wdir = tmp_path / "w"
    wdir.mkdir()
    sd = {k: v for k, v in resnet_source.state_dict().items() if not k.startswith("fc.")}
    torch.save(sd, wdir / "dino_resnet50_pretrain.pth")
    monkeypatch.setenv("QUACAMFM_WEIGHTS_DIR", str(wdir))
    bb = build_backbone("resnet50_dino", scales=(1.0,))
    x = synthetic_images(1, 64)
    torch.testing.assert_close(bb(x), _resnet_reference(resnet_source, x), rtol=1e-5, atol=1e-5)
