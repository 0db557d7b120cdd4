"""Tests of quacamfm.models.backbones.weights: missing weight files and default file names."""

from __future__ import annotations

import pytest

from quacamfm.models.backbones import build_backbone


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
