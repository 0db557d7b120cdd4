"""The camera input of a focal-conditioned pose model (``ModelConfig.focal_input``).

A model trained with ``focal_input=True`` reads, for every frame, its image features and two
more channels, ``log(fx, fy)`` of the frame's crop in isotropic NDC (``f_px / (min(H, W) / 2)``,
:func:`quacamfm.geometry.cameras.focal_px_to_ndc`; 1.0 is a 90-degree view across the shorter
side). :func:`append_focal` puts them after the features, as the model's ``encode`` and
``batch_features`` do; the trunk (``models/velocity.py``) splits them off again. The same image
motion means a smaller rotation through a narrower lens, and without this input the model
cannot tell the two apart.
"""

from __future__ import annotations

from typing import Any

import torch

from quacamfm.geometry.cameras import focal_px_to_ndc

__all__ = ["FOCAL_CHANNELS", "append_focal", "item_focal_ndc"]

#: channels appended to the image features of a frame: log fx, log fy (NDC)
FOCAL_CHANNELS = 2


def item_focal_ndc(item: dict[str, Any]) -> torch.Tensor:
    """NDC focal lengths ``(..., N, 2)`` of an item or batch, from its ``"focal_px"`` and
    ``"image_hw"`` (the crop's intrinsics, see ``data/co3d.py``); ``ValueError`` naming the
    missing key."""
    for key in ("focal_px", "image_hw"):
        if key not in item or item[key] is None:
            raise ValueError(f"a focal-conditioned model (focal_input=True) needs the item's "
                             f"'{key}' (the crop's intrinsics); it has none")
    focal = torch.as_tensor(item["focal_px"], dtype=torch.float32)
    return focal_px_to_ndc(focal, torch.as_tensor(item["image_hw"], dtype=torch.float32))


def append_focal(feats: torch.Tensor, focal_ndc: torch.Tensor | None) -> torch.Tensor:
    """``feats (B, N, D)`` and ``focal_ndc (B, N, 2)`` -> ``(B, N, D + 2)``, the last two
    channels ``log(focal_ndc)``. ``ValueError`` if ``focal_ndc`` is missing, of the wrong shape,
    or not finite and positive (naming the values at fault)."""
    if focal_ndc is None:
        raise ValueError("a focal-conditioned model (focal_input=True) needs focal_ndc, the "
                         "frames' focal lengths in NDC; none was given")
    focal_ndc = torch.as_tensor(focal_ndc, device=feats.device)
    B, N = feats.shape[:2]
    if focal_ndc.shape != (B, N, FOCAL_CHANNELS):
        raise ValueError(f"focal_ndc must have shape ({B}, {N}, {FOCAL_CHANNELS}), got "
                         f"{tuple(focal_ndc.shape)}")
    bad = ~(torch.isfinite(focal_ndc) & (focal_ndc > 0))
    if bad.any():
        frames = sorted({int(i) for i in bad.nonzero()[:, 1]})
        raise ValueError(f"focal_ndc must be finite and positive; frames {frames} have "
                         f"{focal_ndc[bad].tolist()[:4]}")
    return torch.cat([feats, focal_ndc.log().to(feats.dtype)], dim=-1)
