"""Focal length from the verified pairs' fundamental matrices (self-calibration).

Where neither the caller nor EXIF gives a focal length, one shared ratio ``phi`` (focal length
in units of the longer image side, ``f_k = phi * max(H_k, W_k)``, principal point at the image
centre, square pixels) is chosen to make the essential matrices ``E = K_j^T F K_i`` of all
verified pairs as close to essential as possible: an essential matrix has two equal singular
values and a zero one (Mendonca and Cipolla 1999), so the cost of a pair is
``(s1 - s2) / s1`` for the singular values ``s1 >= s2`` of its ``E``, weighted by the pair's
inlier count. ``phi`` is searched on a log grid over ``[0.3, 3]`` (fields of view from about
160 to 19 degrees) and refined by golden-section search.

A single ratio for all photos of unknown focal is the right model for a set taken with one
camera and one zoom setting (the case that matters: phone photos without EXIF). The estimate is
used only when it is well determined:

* at least ``min_pairs`` = 3 pairs (with one pair the cost reaches zero at some focal length
  whatever the noise: one equation, one unknown);
* a minimum at least a factor 1.5 inside the searched range (so the cost is seen to rise on
  both sides), and a focal 1.5 times larger or smaller costing at least ``min_rise`` (10%)
  more -- a flat cost curve (e.g. optical axes meeting at one point, as in
  an orbit around an object, a known degeneracy of focal from F) keeps the guess;
* stability: leaving out each of up to 10 folds of the pairs in turn moves the estimate by
  less than ``max_spread`` (15%, below the error of the usual guess, 1.2 x the longer side,
  for phone photos whose ratio is 0.7-1.0).

Bundle adjustment refines the value either way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["FocalEstimate", "essential_cost", "estimate_focal_ratio"]


@dataclass
class FocalEstimate:
    """``phi``: focal / longer side (``None`` when not well determined); ``raw_phi``: the
    minimiser before the checks; ``cost``: weighted cost at ``raw_phi``; ``rise``: relative
    cost increase 1.5x away from it (the smaller side); ``spread``: largest relative change
    when a fold of pairs is left out; ``num_pairs``."""

    phi: float | None
    raw_phi: float | None
    cost: float
    rise: float
    spread: float
    num_pairs: int


def _K(f: float, c: np.ndarray) -> np.ndarray:
    return np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])


def essential_cost(phi: float, F: Sequence[np.ndarray], pairs: Sequence[tuple[int, int]],
                   weights: np.ndarray, sizes_hw: np.ndarray, known_focal: np.ndarray
                   ) -> float:
    """Weighted mean of ``(s1 - s2) / s1`` over pairs (``F`` maps image ``i`` points to lines in
    ``j``: ``x_j^T F x_i = 0``); ``known_focal[k]`` is NaN where camera ``k`` uses ``phi``."""
    total = 0.0
    for Fm, (i, j), w in zip(F, pairs, weights, strict=True):
        fi = known_focal[i] if np.isfinite(known_focal[i]) else phi * sizes_hw[i].max()
        fj = known_focal[j] if np.isfinite(known_focal[j]) else phi * sizes_hw[j].max()
        E = _K(fj, sizes_hw[j][::-1] / 2).T @ Fm @ _K(fi, sizes_hw[i][::-1] / 2)
        s = np.linalg.svd(E, compute_uv=False)
        total += w * (s[0] - s[1]) / max(s[0], 1e-300)
    return total / max(float(np.sum(weights)), 1e-300)


def _minimise(cost, grid: int) -> tuple[float, int]:
    """Grid search over log phi in [0.3, 3], then golden-section refinement; returns the
    minimiser and the grid index of the best grid point."""
    phis = np.geomspace(0.3, 3.0, grid)
    k = int(np.argmin([cost(p) for p in phis]))
    lo, hi = np.log(phis[max(k - 1, 0)]), np.log(phis[min(k + 1, grid - 1)])
    g = (np.sqrt(5.0) - 1.0) / 2.0
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    ca, cb = cost(np.exp(a)), cost(np.exp(b))
    for _ in range(25):
        if ca < cb:
            hi, b, cb = b, a, ca
            a = hi - g * (hi - lo)
            ca = cost(np.exp(a))
        else:
            lo, a, ca = a, b, cb
            b = lo + g * (hi - lo)
            cb = cost(np.exp(b))
    return float(np.exp((lo + hi) / 2.0)), k


def estimate_focal_ratio(F: Sequence[np.ndarray], pairs: Sequence[tuple[int, int]],
                         weights: Sequence[float], sizes_hw: np.ndarray,
                         known_focal: np.ndarray | None = None, min_pairs: int = 3,
                         min_rise: float = 0.1, max_spread: float = 0.15, grid: int = 61,
                         folds: int = 10) -> FocalEstimate:
    """The shared focal ratio (module docstring).

    Args:
        F: fundamental matrices of the verified pairs (pixel coordinates, centre convention).
        pairs: ``(i, j)`` camera indices of each matrix.
        weights: inlier counts.
        sizes_hw: ``(N, 2)`` image sizes (H, W).
        known_focal: ``(N,)`` focal lengths in pixels where known, NaN elsewhere.
    """
    sizes_hw = np.asarray(sizes_hw, dtype=np.float64).reshape(-1, 2)
    n = len(sizes_hw)
    known = np.full(n, np.nan) if known_focal is None else np.asarray(known_focal, np.float64)
    w = np.asarray(weights, dtype=np.float64)
    m = len(F)
    if m < min_pairs:
        return FocalEstimate(None, None, float("nan"), float("nan"), float("nan"), m)

    def cost_of(sel):
        Fs = [F[i] for i in sel]
        ps = [pairs[i] for i in sel]
        return lambda p: essential_cost(p, Fs, ps, w[sel], sizes_hw, known)

    everything = np.arange(m)
    cost = cost_of(everything)
    phi, k = _minimise(cost, grid)
    c = cost(phi)
    rise = min(cost(phi / 1.5), cost(phi * 1.5)) / max(c, 1e-300) - 1.0
    spread = 0.0
    for fold in range(min(folds, m)):
        keep = everything[everything % min(folds, m) != fold]
        p_fold, _ = _minimise(cost_of(keep), grid)
        spread = max(spread, abs(np.log(p_fold / phi)))
    spread = float(np.expm1(spread))
    inside = 0.3 * 1.5 <= phi <= 3.0 / 1.5 and k not in (0, grid - 1)
    ok = rise >= min_rise and inside and spread < max_spread
    return FocalEstimate(phi if ok else None, phi, float(c), float(rise), spread, m)
