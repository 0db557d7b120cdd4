"""Correspondences for the geometric guidance (:mod:`quacamfm.inference.guidance`), in pixels
of the crops the model sees.

The guidance measures the Sampson error with the item's crop intrinsics (``focal_px``,
``principal_px``: pixels of the ``S x S`` crops in ``item["images"]``), so every match it uses
must be in that frame. Two sources:

* **the matcher interface** (:func:`quacamfm.matching.build_matcher`, the matchers of
  ``quacamfm-sfm``: ``xfeat`` by default, ``sift``, ``aliked``, ``disk``). When the item names
  its photos (``item["paths"]``) and the crop box of each in full-resolution pixels
  (``item["crop_box_px"]``, what :class:`~quacamfm.data.photos.PhotoFolder` gives), the matcher
  runs on the full-resolution photos and its keypoints (full-resolution pixels, centres at
  ``col + 0.5``) are mapped into the crop frame by :func:`to_crop_pixels` -- the same affine map
  that turned the photo's intrinsics into the crop's, so the crop intrinsics stay exact. Matches
  outside the crop are kept: the crop's pinhole model holds on the whole image plane. Otherwise
  (datasets that only hold the crops) the matcher runs on the crops themselves. The matches of
  each pair are filtered by a RANSAC fundamental matrix in crop pixels (pycolmap, seeded) and
  the ``max_matches`` of highest matcher score are kept.
* **OpenCV SIFT on the crops** (``opencv-sift``,
  :func:`quacamfm.matching.opencv_sift.sift_matches`), the original path; the fallback when
  the default matcher's extra (``quacamfm[matching]``) is missing (with one warning).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch

from quacamfm.extras import require as require_extra
from quacamfm.geometry.epipolar import MatchSet
from quacamfm.matching import (
    DEFAULT_MATCHER,
    MATCHERS,
    Matcher,
    MatcherUnavailable,
    build_matcher,
    require,
)
from quacamfm.matching.opencv_sift import SiftConfig, sift_matches
from quacamfm.sfm.verify import ransac_options

__all__ = ["OPENCV_SIFT", "guidance_matcher_names", "check_guidance_matcher", "to_crop_pixels",
           "GuidanceMatcher"]

#: the name of the OpenCV SIFT path (on the crops, the fallback)
OPENCV_SIFT = "opencv-sift"

_warned_fallback = False


def guidance_matcher_names() -> list[str]:
    """The names ``matcher=`` accepts: the matcher interface's and ``opencv-sift``."""
    return sorted(MATCHERS) + [OPENCV_SIFT]


def check_guidance_matcher(name: str) -> str:
    """``name`` normalised, or ``ValueError`` listing the known names."""
    key = str(name).strip().lower()
    if key not in guidance_matcher_names():
        raise ValueError(f"unknown guidance matcher {name!r}; known: "
                         f"{', '.join(guidance_matcher_names())}")
    return key


def to_crop_pixels(xy: np.ndarray, box_xyxy: Any, crop_hw: tuple[int, int]) -> np.ndarray:
    """Full-resolution pixels ``(M, 2)`` -> pixels of the crop ``box_xyxy`` (x0, y0, x1, y1, in
    full-resolution pixels) resized to ``crop_hw``; both in the pixel-corner-at-0 convention
    (centres at ``col + 0.5``), so the map is ``(x - x0) * w / (x1 - x0)`` exactly, the map
    :func:`quacamfm.data.transforms.crop_intrinsics` applies to the principal point."""
    b = np.asarray(box_xyxy, dtype=np.float64).reshape(4)
    out = np.asarray(xy, dtype=np.float64).reshape(-1, 2).copy()
    out[:, 0] = (out[:, 0] - b[0]) * (crop_hw[1] / (b[2] - b[0]))
    out[:, 1] = (out[:, 1] - b[1]) * (crop_hw[0] / (b[3] - b[1]))
    return out


def _fallback_warning(reason: str) -> None:
    global _warned_fallback
    if not _warned_fallback:
        _warned_fallback = True
        warnings.warn(f"quacamfm-guided: the default matcher {DEFAULT_MATCHER!r} is not "
                      f"available ({reason}); using OpenCV SIFT on the crops instead",
                      RuntimeWarning, stacklevel=3)


class GuidanceMatcher:
    """The correspondences of one item for the guidance (module docstring).

    Args:
        name: a name of :func:`guidance_matcher_names`; ``None``: ``xfeat`` (the default of
            ``quacamfm-sfm``) when the ``matching`` extra is installed, else ``opencv-sift``
            with one warning.
        device: torch device of a learned matcher.

    :attr:`name` is the path used. ``MatcherUnavailable`` / ``MissingExtraError`` (naming the
    ``pip install`` command) when the named path's packages are missing.
    """

    def __init__(self, name: str | None = None, device: str = "cpu") -> None:
        self.matcher: Matcher | None = None
        if name is None:
            try:
                self.matcher = build_matcher(DEFAULT_MATCHER, device=device)
                require("pycolmap", extra="matching")  # the RANSAC filter
                self.name = DEFAULT_MATCHER
            except MatcherUnavailable as exc:
                self.matcher = None
                _fallback_warning(str(exc))
                self.name = OPENCV_SIFT
        else:
            self.name = check_guidance_matcher(name)
            if self.name != OPENCV_SIFT:
                kw = {"device": device} if self.name in ("xfeat", "aliked", "disk") else {}
                self.matcher = build_matcher(self.name, **kw)
                require("pycolmap", extra="matching")
        if self.matcher is None:
            require_extra("cv2", "guidance", "quacamfm-guided with matcher=opencv-sift")

    def __call__(self, item: dict[str, Any], images: torch.Tensor, sift: SiftConfig,
                 originals: bool = True) -> tuple[MatchSet, dict[str, Any]]:
        """``images (N, 3, S, S)``: the crops the guidance uses (``item["images"]``); ``sift``:
        the matching settings of :meth:`GuidanceConfig.sift`. Returns the matches in crop pixels
        and ``{"matcher", "match_source"}`` (``"originals"`` or ``"crops"``)."""
        if self.matcher is None:
            return sift_matches(images, sift), {"matcher": self.name, "match_source": "crops"}
        n = int(images.shape[0])
        crop_hw = (int(images.shape[-2]), int(images.shape[-1]))
        paths, boxes = item.get("paths"), item.get("crop_box_px")
        use_originals = bool(originals) and paths is not None and boxes is not None \
            and len(paths) == n and len(boxes) == n
        if use_originals:
            feats = self.matcher.extract_all(list(paths))
            boxes = np.asarray(torch.as_tensor(boxes, dtype=torch.float64))
            xy = [to_crop_pixels(f.keypoints, boxes[k], crop_hw) for k, f in enumerate(feats)]
        else:
            feats = self.matcher.extract_all([im.detach().cpu() for im in images])
            xy = [f.keypoints for f in feats]  # the crops are the full-resolution images
        pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        matched = self.matcher.match_pairs(feats, pairs)
        pycolmap = require("pycolmap", extra="matching")
        out: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        for (i, j), m in matched.items():
            if len(m) < sift.min_matches:
                continue
            pi, pj, score = xy[i][m.idx_i], xy[j][m.idx_j], m.scores
            if sift.ransac:
                opts = ransac_options(sift.ransac_px, seed=0)
                res = pycolmap.estimate_fundamental_matrix(pi, pj, opts)
                if res is None:
                    continue
                inl = np.asarray(res["inlier_mask"], dtype=bool).reshape(-1)
                pi, pj, score = pi[inl], pj[inl], score[inl]
            keep = np.argsort(-score, kind="stable")[: sift.max_matches]
            if len(keep) >= sift.min_matches:
                out[(i, j)] = (pi[keep], pj[keep])
        source = "originals" if use_originals else "crops"
        return MatchSet.from_lists(out, n, sift.min_matches), {"matcher": self.name,
                                                               "match_source": source}

    def describe(self) -> dict[str, Any]:
        """JSON-able settings of the path used."""
        return self.matcher.describe() if self.matcher is not None else {"name": self.name}
