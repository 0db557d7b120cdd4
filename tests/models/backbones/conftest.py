"""Fixtures of the backbone tests: synthetic images and the embedded EfficientNet-Lite0."""

from __future__ import annotations

import pytest
import torch

from quacamfm.models.backbones import build_backbone

torch.set_num_threads(1)


def _synthetic_images(b: int, s: int, seed: int = 0) -> torch.Tensor:
    """Smooth deterministic pattern plus seeded noise, in [0, 1], (B, 3, S, S)."""
    g = torch.Generator().manual_seed(seed)
    yy, xx = torch.meshgrid(torch.linspace(0, 1, s), torch.linspace(0, 1, s), indexing="ij")
    base = torch.stack([xx, yy, 0.5 + 0.5 * torch.sin(6.0 * (xx + yy))])
    imgs = base.expand(b, 3, s, s) * 0.7 + 0.3 * torch.rand(b, 3, s, s, generator=g)
    return imgs.clamp(0, 1)


@pytest.fixture(scope="session")
def synthetic_images():
    """``synthetic_images(b, s, seed=0)`` -> seeded test images (B, 3, S, S) in [0, 1]."""
    return _synthetic_images


@pytest.fixture(scope="module")
def lite0():
    return build_backbone("efficientnet_lite0")
