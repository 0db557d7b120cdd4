"""The feature wrapper every backbone shares: images (B, 3, S, S) in [0, 1] -> features (B, D_out).

A :class:`Backbone` normalises its own input, runs its trunk at several scales of the input
resolution (default 1, 1/2, 1/3, as in the paper), pools each final feature map and averages the
pooled vectors over the scales:

* ``grid=1``: the global descriptor (global average pool of the map for the CNNs; the CLS token
  after the final norm for the ViT), ``D_out = C``.
* ``grid=g > 1``: a ``g x g`` adaptive average pool of the final map (the patch tokens after the
  final norm for the ViT), flattened channel-major (``(C, g, g)`` -> ``C * g * g``), so
  ``D_out = g * g * C``. A frozen backbone's global average discards where things are in the
  image, i.e. most of the viewpoint; the coarse grid keeps some of it.

A family whose trunk gives a global token (the ViT) overrides :meth:`Backbone._feature_map`.

Partial fine-tuning (:meth:`Backbone.set_trainable_blocks`): a frozen backbone whose trunk lists
its stages in forward order (``trunk.stages()``, their composition equal to ``trunk(x)``; the
first ``trunk.fixed_stages`` of them, e.g. the stem, never train) can unfreeze its last ``k``
stages. The stages below run without autograd (``torch.no_grad``: no graph is kept for them);
the whole backbone stays in eval mode, so every BatchNorm keeps its ImageNet running statistics
(a batch of 64 crops from a few sequences would give noisy batch statistics, and the features at
step 0 are exactly those of the frozen backbone); only the weights of the top ``k`` stages
(convolutions, BatchNorm scales and shifts) receive gradients. Such a trunk runs in the
channels-last memory format (its convolutions about 1.7x faster on one CPU thread here than in
the default format, forward and backward; the features agree to ~1e-6 of their scale), a frozen
backbone (``k = 0``) in the default one as before.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["Backbone", "DEFAULT_SCALES", "IMAGENET_MEAN", "IMAGENET_STD", "NORMALIZATIONS"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

#: input normalisation name -> (mean, std) applied to RGB in [0, 1]
NORMALIZATIONS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "imagenet": (IMAGENET_MEAN, IMAGENET_STD),
    "minus1_1": ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5)),
    "unit": ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
}

#: the paper's input scales (1, 1/2, 1/3 of the input resolution)
DEFAULT_SCALES: tuple[float, ...] = (1.0, 0.5, 1.0 / 3.0)


class Backbone(nn.Module):
    """A trunk producing a feature map, wrapped with normalisation, multi-scale and pooling.

    Attributes: ``name``, ``feat_dim`` (D_out), ``input_size`` (nominal S), ``channels`` (C of
    the final map), ``scales``, ``grid``, ``frozen``, ``weights_id`` (``"embedded:<sha256>"``,
    ``"file:<sha256>"``, ``"random:seed=<s>"`` or ``"hub:<id>"``).

    ``forward(images (B, 3, S, S) float RGB in [0, 1]) -> (B, feat_dim)``.
    """

    def __init__(
        self,
        *,
        name: str,
        trunk: nn.Module,
        channels: int,
        input_size: int,
        norm: str,
        scales: Sequence[float] = DEFAULT_SCALES,
        grid: int = 1,
        frozen: bool = True,
        weights_id: str,
        size_multiple: int = 1,
        extra_config: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        scales = tuple(float(s) for s in scales)
        if not scales or any(not (0.0 < s <= 4.0) for s in scales):
            raise ValueError(f"scales must be a non-empty list of values in (0, 4], got {scales}")
        if int(grid) != grid or grid < 1:
            raise ValueError(f"grid must be a positive integer, got {grid!r}")
        if norm not in NORMALIZATIONS:
            raise ValueError(f"unknown normalisation {norm!r}; choose from {list(NORMALIZATIONS)}")
        self.name = name
        self.trunk = trunk
        self.channels = int(channels)
        self.input_size = int(input_size)
        self.norm = norm
        self.scales = scales
        self.grid = int(grid)
        self.weights_id = weights_id
        self.size_multiple = int(size_multiple)
        self.extra_config = dict(extra_config or {})
        self.feat_dim = self.channels * self.grid * self.grid
        mean, std = NORMALIZATIONS[norm]
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        self.frozen = bool(frozen)
        self.trainable_blocks = 0
        self._top: tuple[nn.Module, ...] = ()
        self._below: tuple[nn.Module, ...] = ()
        if self.frozen:
            for p in self.trunk.parameters():
                p.requires_grad_(False)
        self.train(False)

    def set_trainable_blocks(self, k: int) -> Backbone:
        """Unfreeze the last ``k`` stages of a frozen trunk (see the module docstring); ``k = 0``
        leaves the backbone as it is. ``ValueError`` naming the value when the backbone is not
        frozen, its trunk lists no stages, or ``k`` exceeds the stages that may train."""
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"trainable_blocks must be an integer >= 0, got {k!r}")
        if k == 0:
            return self
        if not self.frozen:
            raise ValueError(f"backbone '{self.name}': trainable_blocks={k} needs a frozen "
                             "backbone (frozen=False already trains all of it)")
        if self.trainable_blocks:
            raise ValueError(f"backbone '{self.name}': trainable blocks already set "
                             f"({self.trainable_blocks})")
        stages_of = getattr(self.trunk, "stages", None)
        if stages_of is None:
            raise ValueError(f"backbone '{self.name}' does not support trainable_blocks (its "
                             "trunk lists no stages); use trainable_blocks=0")
        stages = tuple(stages_of())
        n_max = len(stages) - int(getattr(self.trunk, "fixed_stages", 0))
        if k > n_max:
            where = self.extra_config.get("layer", "final map")
            raise ValueError(f"backbone '{self.name}' ({where}): trainable_blocks={k} exceeds "
                             f"the {n_max} stages that can train")
        self._below, self._top = stages[:-k], stages[-k:]
        self.trunk.to(memory_format=torch.channels_last)
        for stage in self._top:
            for p in stage.parameters():
                p.requires_grad_(True)
        self.trainable_blocks = k
        self.extra_config["trainable_blocks"] = k  # its features are not the frozen ones
        return self

    # -- frozen handling
    def train(self, mode: bool = True) -> Backbone:
        """Like ``nn.Module.train`` but a frozen backbone always stays in eval mode."""
        super().train(mode and not self.frozen)
        return self

    def config(self) -> dict[str, Any]:
        """Everything that determines the features (stored in feature-cache metadata)."""
        return {
            "backbone": self.name,
            "weights": self.weights_id,
            "input_size": self.input_size,
            "norm": self.norm,
            "scales": [round(s, 6) for s in self.scales],
            "grid": self.grid,
            "feat_dim": self.feat_dim,
            **self.extra_config,
        }

    # -- features
    def _feature_map(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Normalised images -> (final map (B, C, h, w), global token (B, C) or None)."""
        if self.trainable_blocks:
            x = x.contiguous(memory_format=torch.channels_last)
            with torch.no_grad():  # the frozen stages: no autograd graph
                for stage in self._below:
                    x = stage(x)
            for stage in self._top:
                x = stage(x)
            return x, None
        return self.trunk(x), None

    def _scaled_size(self, s: int, scale: float) -> int:
        size = s * scale
        m = self.size_multiple
        if m > 1:
            return max(m, int(round(size / m)) * m)
        return max(8, int(round(size)))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(
                f"backbone '{self.name}' expects images of shape (B, 3, S, S), got "
                f"{tuple(images.shape)}"
            )
        if not images.is_floating_point():
            raise ValueError(
                f"backbone '{self.name}' expects float images in [0, 1], got {images.dtype}"
            )
        if images.numel() and (images.amax() > 2.0 or images.amin() < -1.0):
            raise ValueError(
                f"backbone '{self.name}' expects images in [0, 1], got values in "
                f"[{images.amin().item():.3g}, {images.amax().item():.3g}]"
            )
        ctx = torch.no_grad() if self.frozen and not self.trainable_blocks \
            else contextlib.nullcontext()
        with ctx:
            x = (images - self.mean.to(images)) / self.std.to(images)
            h, w = x.shape[-2:]
            total = None
            for scale in self.scales:
                size = (self._scaled_size(h, scale), self._scaled_size(w, scale))
                xs = x
                if size != (h, w):
                    xs = F.interpolate(
                        x, size=size, mode="bilinear", align_corners=False, antialias=True
                    )
                fmap, token = self._feature_map(xs)
                if self.grid == 1 and token is not None:
                    feat = token
                else:
                    feat = F.adaptive_avg_pool2d(fmap, self.grid).flatten(1)
                total = feat if total is None else total + feat
            return total / len(self.scales)
