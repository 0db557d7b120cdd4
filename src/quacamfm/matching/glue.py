"""The matching step shared by the LightGlue-family matchers (:mod:`.lightglue`: LightGlue on
ALIKED / DISK; :mod:`.xfeat`: LighterGlue on XFeat).

Both keep, in :attr:`Features.extra`, the keypoints in the pixels of the network's input image
(``"kp_net"``, ``(K, 2)`` x / y) and that image's size (``"net_wh"``); the glue network takes
those, not the full-resolution coordinates of :attr:`Features.xy`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from .base import Features, Matches

__all__ = ["glue_match"]


def _side(f: Features, device: torch.device | str) -> dict[str, torch.Tensor]:
    return {"keypoints": f.extra["kp_net"][None].float().to(device),
            "descriptors": f.descriptors[None].to(device),
            "image_size": torch.tensor([f.extra["net_wh"]], dtype=torch.float32, device=device)}


@torch.inference_mode()
def glue_match(glue: Any, f_i: Features, f_j: Features, device: torch.device | str) -> Matches:
    """Match two images' features with a LightGlue-style network ``glue`` (called with
    ``{"image0": ..., "image1": ...}``, returning ``"matches"`` ``(1, M, 2)`` and ``"scores"``
    ``(1, M)``); confidences are clipped to [0, 1]."""
    out = glue({"image0": _side(f_i, device), "image1": _side(f_j, device)})
    m = out["matches"][0].cpu().numpy()
    s = out["scores"][0].cpu().numpy()
    return Matches(m[:, 0], m[:, 1], np.clip(s, 0.0, 1.0))
