"""Tests of the backbone registry (quacamfm.models.backbones)."""

from __future__ import annotations

import pytest

from quacamfm.models.backbones import BACKBONES, build_backbone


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
