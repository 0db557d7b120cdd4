"""SIFT correspondences with OpenCV (Lowe's ratio test, mutual consistency, RANSAC
fundamental-matrix filter), for the geometric guidance of the flow.

Key points are returned with pixel centres at ``(col + 0.5, row + 0.5)`` (OpenCV's are shifted
by +0.5 to match the datasets' intrinsics convention).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from quacamfm.extras import require
from quacamfm.geometry.epipolar import MatchSet

__all__ = ["SiftConfig", "sift_matches", "to_gray_u8"]


def to_gray_u8(img: Any) -> np.ndarray:
    a = img.detach().cpu().numpy() if isinstance(img, torch.Tensor) else np.asarray(img)
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = np.moveaxis(a, 0, -1)  # CHW -> HWC
    if a.dtype != np.uint8:
        a = np.clip(a.astype(np.float64) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if a.ndim == 3:
        a = a[..., :3].mean(-1).astype(np.uint8) if a.shape[-1] >= 3 else a[..., 0]
    if a.ndim != 2:
        raise ValueError(f"image must be (H, W), (H, W, C) or (C, H, W), got shape {a.shape}")
    return np.ascontiguousarray(a)


@dataclass(frozen=True)
class SiftConfig:
    """Settings of :func:`sift_matches`."""

    ratio: float = 0.8  # Lowe's ratio test
    min_matches: int = 12  # a pair needs this many matches to be kept
    max_matches: int = 256  # per pair, the best by ratio are kept
    ransac: bool = True  # filter matches with a RANSAC fundamental matrix
    ransac_px: float = 2.0
    max_features: int = 1000  # SIFT key points per image


def sift_matches(images: Any, cfg: SiftConfig | None = None) -> MatchSet:
    """SIFT correspondences between every pair of ``images``.

    Args:
        images: ``(N, 3, H, W)`` float tensor in [0, 1] (the model crops), or a list of
            ``(H, W)`` / ``(H, W, 3)`` uint8 or float arrays.
        cfg: matching settings (``ratio``, ``min_matches``, ``max_matches``, ``ransac``...).

    Returns a :class:`~quacamfm.geometry.epipolar.MatchSet` in pixel coordinates with pixel
    centres at ``+0.5``. Needs OpenCV (``pip install "quacamfm[guidance]"``).
    """
    cv2 = require("cv2", "guidance", "SIFT matching (quacamfm-guided)")
    cfg = cfg or SiftConfig()
    grays = [to_gray_u8(im) for im in images]
    n = len(grays)
    sift = cv2.SIFT_create(nfeatures=int(cfg.max_features))
    kps, descs = [], []
    for g in grays:
        kp, d = sift.detectAndCompute(g, None)
        kps.append(np.array([k.pt for k in kp], dtype=np.float64).reshape(-1, 2) + 0.5)
        descs.append(d)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    out: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for i in range(n):
        for j in range(i + 1, n):
            di, dj = descs[i], descs[j]
            if di is None or dj is None or len(di) < 2 or len(dj) < 2:
                continue
            fwd = matcher.knnMatch(di, dj, k=2)
            bwd = {m[0].queryIdx: m[0].trainIdx for m in matcher.knnMatch(dj, di, k=2) if m}
            good = []
            for m in fwd:
                if len(m) < 2:
                    continue
                a, b = m
                if a.distance < cfg.ratio * b.distance and bwd.get(a.trainIdx) == a.queryIdx:
                    good.append((a.distance / max(b.distance, 1e-9), a.queryIdx, a.trainIdx))
            if len(good) < cfg.min_matches:
                continue
            good.sort()
            good = good[: cfg.max_matches]
            pi = kps[i][[g[1] for g in good]]
            pj = kps[j][[g[2] for g in good]]
            if cfg.ransac:
                _F, inl = cv2.findFundamentalMat(pi, pj, cv2.FM_RANSAC, cfg.ransac_px, 0.999)
                if inl is None:
                    continue
                inl = inl.ravel().astype(bool)
                pi, pj = pi[inl], pj[inl]
            if len(pi) >= cfg.min_matches:
                out[(i, j)] = (pi, pj)
    return MatchSet.from_lists(out, n, cfg.min_matches)
