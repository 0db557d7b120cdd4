"""``resnet50`` and ``resnet50_dino``: torchvision ResNet-50 with ImageNet or DINO weights.

``resnet50`` takes a local torchvision-format file (ImageNet) or random weights;
``resnet50_dino`` the DINO checkpoint ``dino_resnet50_pretrain.pth`` (local file). The feature
map is the output of ``layer4`` (2048 channels); the classifier is dropped.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
from torch import nn

from .weights import load_weights, seeded, unwrap_state_dict
from .wrapper import DEFAULT_SCALES, Backbone

__all__ = ["RESNET_FILES", "build_resnet50", "build_resnet50_dino", "map_resnet_state_dict"]

#: backbone name -> default weight file names searched for ``weights=None``
RESNET_FILES: dict[str, tuple[str, ...]] = {
    "resnet50": ("resnet50-11ad3fa6.pth", "resnet50-0676ba61.pth"),
    "resnet50_dino": ("dino_resnet50_pretrain.pth",),
}


def map_resnet_state_dict(sd: Mapping[str, Any], path: str = "<dict>") -> dict[str, torch.Tensor]:
    """torchvision / DINO ResNet-50 checkpoint -> torchvision keys without the classifier."""
    sd = unwrap_state_dict(sd, path)
    return {k: v for k, v in sd.items() if not k.startswith(("fc.", "head."))}


class _ResNetTrunk(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        m = self.model
        x = m.maxpool(m.relu(m.bn1(m.conv1(x))))
        return m.layer4(m.layer3(m.layer2(m.layer1(x))))


def _make_resnet_builder(name: str) -> Callable[..., Backbone]:
    def build(
        weights: str | os.PathLike | None,
        frozen: bool,
        grid: int,
        scales: Sequence[float] = DEFAULT_SCALES,
        input_size: int = 224,
        seed: int = 0,
    ) -> Backbone:
        import torchvision

        with seeded(seed):
            model = torchvision.models.resnet50(weights=None)
        model.fc = nn.Identity()
        weights_id = load_weights(
            model,
            name,
            weights,
            seed=seed,
            key_map=map_resnet_state_dict,
            default_files=RESNET_FILES[name],
        )
        return Backbone(
            name=name,
            trunk=_ResNetTrunk(model),
            channels=2048,
            input_size=input_size,
            norm="imagenet",
            scales=scales,
            grid=grid,
            frozen=frozen,
            weights_id=weights_id,
        )

    build.__name__ = build.__qualname__ = f"build_{name}"
    build.__doc__ = f"torchvision ResNet-50 backbone ``{name}``."
    return build


build_resnet50 = _make_resnet_builder("resnet50")
build_resnet50_dino = _make_resnet_builder("resnet50_dino")
