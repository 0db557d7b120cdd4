"""``tiny_cnn``: a tiny randomly initialised (seeded) CNN for fast tests."""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence

import torch
from torch import nn

from .weights import load_weights
from .wrapper import DEFAULT_SCALES, Backbone

__all__ = ["TinyCNN", "build_tiny_cnn"]


class TinyCNN(nn.Module):
    """Four stride-2 conv layers (3 -> 16 -> 32 -> 32 -> C), seeded init; for fast tests."""

    def __init__(self, channels: int = 32, seed: int = 0) -> None:
        super().__init__()
        gen = torch.Generator().manual_seed(seed)
        widths = [3, 16, 32, 32, channels]
        layers: list[nn.Module] = []
        for cin, cout in zip(widths[:-1], widths[1:], strict=True):
            conv = nn.Conv2d(cin, cout, 3, stride=2, padding=1)
            nn.init.kaiming_uniform_(conv.weight, a=0.1, nonlinearity="leaky_relu", generator=gen)
            with torch.no_grad():
                conv.bias.uniform_(-0.1, 0.1, generator=gen)
            layers += [conv, nn.LeakyReLU(0.1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def stages(self) -> list[nn.Module]:
        """The four conv + activation pairs in forward order (any of them may train)."""
        layers = list(self.net)
        return [nn.Sequential(*layers[i : i + 2]) for i in range(0, len(layers), 2)]


def _strip_module_prefix(sd: dict[str, torch.Tensor], path: str) -> Mapping[str, torch.Tensor]:
    return {re.sub(r"^(module\.)?", "", k): v for k, v in sd.items()}


def build_tiny_cnn(
    weights: str | os.PathLike | None,
    frozen: bool,
    grid: int,
    scales: Sequence[float] = DEFAULT_SCALES,
    input_size: int = 64,
    channels: int = 32,
    seed: int = 0,
) -> Backbone:
    """Tiny CNN backbone; ``weights=None`` means the seeded random initialisation."""
    trunk = TinyCNN(channels=channels, seed=seed)
    weights_id = load_weights(
        trunk,
        "tiny_cnn",
        "random" if weights is None else weights,
        seed=seed,
        key_map=_strip_module_prefix,
    )
    return Backbone(
        name="tiny_cnn",
        trunk=trunk,
        channels=channels,
        input_size=input_size,
        norm="imagenet",
        scales=scales,
        grid=grid,
        frozen=frozen,
        weights_id=weights_id,
    )
