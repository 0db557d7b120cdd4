"""``dino_vits16``: the paper's DINO ViT-S/16 (timm ``vit_small_patch16_224``).

Built with ``dynamic_img_size=True`` so the positional embedding is interpolated for other input
sizes. Weights: a local file in the official DINO format (``dino_deitsmall16_pretrain.pth``,
optionally a full training checkpoint with a ``teacher``/``student`` dict and
``module.``/``backbone.`` prefixes) or timm's format; ``"hub"`` downloads
``hf_hub:timm/vit_small_patch16_224.dino`` (only when asked, online). The feature is the CLS
token after the final norm (``grid=1``) or the grid-pooled patch tokens (``grid > 1``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from .weights import load_weights, seeded, unwrap_state_dict
from .wrapper import DEFAULT_SCALES, Backbone

__all__ = ["DINO_VITS16_FILES", "ViTBackbone", "build_dino_vits16", "map_dino_vit_state_dict"]

#: default weight file names searched for ``weights=None``
DINO_VITS16_FILES = ("dino_deitsmall16_pretrain.pth",)

_HUB_ID = "hf_hub:timm/vit_small_patch16_224.dino"


def map_dino_vit_state_dict(sd: Mapping[str, Any], path: str = "<dict>") -> dict[str, torch.Tensor]:
    """Official DINO ViT checkpoint (or timm's format) -> timm ``VisionTransformer`` keys.

    Accepts the released backbone file (``cls_token``, ``pos_embed``, ``patch_embed.proj.*``,
    ``blocks.{i}.*``, ``norm.*``) or a training checkpoint (``teacher``/``student`` dict with
    ``module.``/``backbone.`` prefixes). The DINO projection head and any classifier
    (``head.*``) are dropped: the backbone has no head.
    """
    sd = unwrap_state_dict(sd, path)
    return {k: v for k, v in sd.items() if not k.startswith(("head.", "fc_norm."))}


class ViTBackbone(Backbone):
    """ViT: grid=1 -> CLS token after the final norm; grid>1 -> pooled patch tokens."""

    def _feature_map(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        vit = self.trunk
        tokens = vit.forward_features(x)  # (B, P + h*w, C), final norm applied
        p = vit.num_prefix_tokens
        ph, pw = vit.patch_embed.patch_size
        gh, gw = x.shape[-2] // ph, x.shape[-1] // pw
        patches = tokens[:, p:]
        fmap = patches.transpose(1, 2).reshape(x.shape[0], -1, gh, gw)
        return fmap, tokens[:, 0]


def _dino_key_map(vit: nn.Module):
    """Key map of a DINO file onto ``vit``, resampling a positional embedding of another size."""

    def key_map(raw: dict[str, torch.Tensor], path: str) -> Mapping[str, torch.Tensor]:
        sd = map_dino_vit_state_dict(raw, path)
        own = vit.state_dict()
        if "pos_embed" in sd and sd["pos_embed"].shape != own["pos_embed"].shape:
            from timm.layers import resample_abs_pos_embed

            grid_hw = vit.patch_embed.grid_size
            sd["pos_embed"] = resample_abs_pos_embed(
                sd["pos_embed"], list(grid_hw), num_prefix_tokens=vit.num_prefix_tokens
            )
        return sd

    return key_map


def build_dino_vits16(
    weights: str | os.PathLike | None,
    frozen: bool,
    grid: int,
    scales: Sequence[float] = DEFAULT_SCALES,
    input_size: int = 224,
    seed: int = 0,
) -> Backbone:
    """DINO ViT-S/16 backbone (``weights="hub"`` fetches timm's DINO weights online)."""
    import timm

    if weights == "hub":
        try:
            vit = timm.create_model(_HUB_ID, pretrained=True, num_classes=0, dynamic_img_size=True)
        except Exception as exc:
            raise FileNotFoundError(f"could not fetch {_HUB_ID} from the Hub: {exc}") from exc
        weights_id = f"hub:{_HUB_ID}"
    else:
        with seeded(seed):
            vit = timm.create_model(
                "vit_small_patch16_224", pretrained=False, num_classes=0, dynamic_img_size=True
            )
        weights_id = load_weights(
            vit,
            "dino_vits16",
            weights,
            seed=seed,
            key_map=_dino_key_map(vit),
            default_files=DINO_VITS16_FILES,
            hint=" or weights='hub' (online)",
        )
    # ImageNet mean/std: what DINO was trained with (and timm's .dino config).
    return ViTBackbone(
        name="dino_vits16",
        trunk=vit,
        channels=vit.num_features,
        input_size=input_size,
        norm="imagenet",
        scales=scales,
        grid=grid,
        frozen=frozen,
        weights_id=weights_id,
        size_multiple=vit.patch_embed.patch_size[0],
        extra_config={"feature": "cls_token" if grid == 1 else "patch_tokens_grid"},
    )
