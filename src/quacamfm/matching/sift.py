"""SIFT through pycolmap (COLMAP's extractor) and ratio-test mutual matching.

Extraction: ``pycolmap.FeatureExtractor`` (SIFT, CPU, L1-root normalised descriptors) on the
greyscale image resized so the longer side is ``max_side``; COLMAP's keypoints already use
the pixel-centre ``(col + 0.5, row + 0.5)`` convention. Matching:
:func:`~quacamfm.matching.descriptor_nn.mutual_nn_ratio` with COLMAP's defaults (ratio 0.8,
angle 0.7, cross check) -- in torch, because COLMAP's CPU brute-force matcher took about 40 s
for one pair of 9,700 features here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from .base import Features, Matcher, Matches, require
from .descriptor_nn import mutual_nn_ratio
from .images import load_image, to_full_resolution

__all__ = ["SiftMatcher"]


class SiftMatcher(Matcher):
    """COLMAP SIFT features, mutual nearest neighbours with the ratio test.

    Args:
        max_side: longer image side for extraction (``None``: full resolution).
        max_features: SIFT features kept per image (4096, the project's COLMAP baseline's
            budget; matching time grows with its square).
        max_ratio, max_distance: ratio test and largest descriptor angle (radians).
        num_threads: COLMAP extraction threads.
    """

    name = "sift"

    def __init__(self, max_side: int | None = 1600, max_features: int = 4096,
                 max_ratio: float = 0.8, max_distance: float = 0.7, num_threads: int = 1
                 ) -> None:
        pycolmap = require("pycolmap", extra="matching")
        opts = pycolmap.FeatureExtractionOptions()
        opts.use_gpu = False
        opts.num_threads = int(num_threads)
        opts.sift.max_num_features = int(max_features)
        self._extractor = pycolmap.FeatureExtractor.create(opts, pycolmap.Device.cpu)
        self._pycolmap = pycolmap
        self.max_side = None if max_side is None else int(max_side)
        self.max_features = int(max_features)
        self.max_ratio, self.max_distance = float(max_ratio), float(max_distance)

    def extract(self, image: Any) -> Features:
        loaded = load_image(image, self.max_side)
        grey = loaded.rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
        grey = np.ascontiguousarray(np.clip(grey * 255.0 + 0.5, 0, 255).astype(np.uint8))
        kp, desc = self._extractor.extract_from_uint8_array(grey)
        kp = self._pycolmap.keypoints_to_matrix(kp)
        d = np.asarray(desc.data, dtype=np.float32).reshape(len(kp), 128)  # 0 rows if blank
        d = torch.from_numpy(d)
        d = d / d.norm(dim=1, keepdim=True).clamp_min(1e-12)
        xy = to_full_resolution(kp[:, :2], loaded)
        return Features(xy, d, np.ones(len(xy), np.float32), loaded.full_hw,
                        {"net_hw": loaded.rgb.shape[:2]})

    def match(self, f_i: Features, f_j: Features) -> Matches:
        return mutual_nn_ratio(f_i.descriptors, f_j.descriptors, self.max_ratio,
                               self.max_distance)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "max_side": self.max_side, "max_features": self.max_features,
                "max_ratio": self.max_ratio, "max_distance": self.max_distance}
