"""Focal length from the matches when neither the caller nor EXIF gives it (self-calibration).

One ratio ``phi`` (focal length in units of the longer image side, ``f_k = phi * max(H_k, W_k)``,
principal point at the image centre, square pixels) is shared by the photos of unknown focal
-- the model of a set taken with one camera and one zoom setting, the usual case. For each
``phi`` of a log grid over ``[0.45, 2]`` (fields of view of about 130 to 28 degrees, steps of
about 10%), an essential matrix is fitted by LO-RANSAC (pycolmap, 4 px) to all matches of the
10 verified pairs with the most inliers; the score of ``phi`` is the total number of
E-inliers: with the right focal length the essential matrix explains the matches as well as a
fundamental matrix does, with a wrong one fewer. (The F-inliers alone would not do: an E fits
them at almost any focal length.)

The estimate replaces the guess (``guess`` x the longer side, COLMAP's 1.2) only when the data
prefer it clearly: its inlier count exceeds the guess's by more than twice the count noise,
``2 sqrt(count at the guess)`` (counts of a RANSAC consensus fluctuate like counts). A flat
curve -- few matches, or a configuration where the focal length is not observable, as when
the optical axes meet at one point -- keeps the guess. Bundle adjustment refines the value
either way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quacamfm.matching import require

__all__ = ["FocalEstimate", "essential_inliers", "estimate_focal_ratio", "PHI_GRID"]

#: the focal ratios tried
PHI_GRID = np.geomspace(0.45, 2.0, 15)


@dataclass
class FocalEstimate:
    """``phi``: the focal ratio to use (``None``: keep the guess); ``best_phi``: the grid value
    with the most E-inliers; ``inliers``: ``(len(PHI_GRID),)`` totals; ``at_guess``: the total
    at the guess; ``num_pairs``: pairs used."""

    phi: float | None
    best_phi: float | None
    inliers: list[int]
    at_guess: int
    num_pairs: int


def essential_inliers(points_i: np.ndarray, points_j: np.ndarray, hw_i: Sequence[float],
                      hw_j: Sequence[float], focal_i: float, focal_j: float,
                      max_error: float = 4.0, seed: int = 0) -> int:
    """E-inliers of one pair with these focal lengths (principal points at the centres)."""
    pycolmap = require("pycolmap", extra="matching")
    cams = []
    for (h, w), f in ((hw_i, focal_i), (hw_j, focal_j)):
        cam = pycolmap.Camera.create_from_model_name(0, "SIMPLE_PINHOLE", float(f), int(w),
                                                     int(h))
        cam.params = np.array([float(f), w / 2.0, h / 2.0])
        cams.append(cam)
    opts = pycolmap.RANSACOptions()
    opts.max_error = float(max_error)
    opts.random_seed = int(seed)
    opts.max_num_trials = 2000  # verified pairs: about 200 trials suffice at 50% inliers
    res = pycolmap.estimate_essential_matrix(np.asarray(points_i, np.float64),
                                             np.asarray(points_j, np.float64), cams[0], cams[1],
                                             opts)
    return 0 if res is None else int(res["num_inliers"])


def estimate_focal_ratio(pair_points: Sequence[tuple[int, int, np.ndarray, np.ndarray]],
                         sizes_hw: np.ndarray, known_focal: np.ndarray | None = None,
                         guess: float = 1.2, max_pairs: int = 10, max_error: float = 4.0,
                         seed: int = 0) -> FocalEstimate:
    """The shared focal ratio (module docstring).

    Args:
        pair_points: ``(i, j, points_i (K, 2), points_j (K, 2))`` matched pixels of verified
            pairs (pixel-centre convention), strongest first or in any order.
        sizes_hw: ``(N, 2)`` image sizes (H, W).
        known_focal: ``(N,)`` focal lengths in pixels where known, NaN where ``phi`` applies.
        guess: the ratio used when the data do not decide.
        max_pairs: only the pairs with the most matches are used (time).
    """
    sizes_hw = np.asarray(sizes_hw, dtype=np.float64).reshape(-1, 2)
    n = len(sizes_hw)
    known = np.full(n, np.nan) if known_focal is None else np.asarray(known_focal, np.float64)
    use = sorted(pair_points, key=lambda p: -len(p[2]))[:max_pairs]
    use = [p for p in use if len(p[2]) >= 8]
    if not use:
        return FocalEstimate(None, None, [], 0, 0)

    def total(phi: float) -> int:
        out = 0
        for i, j, a, b in use:
            fi = known[i] if np.isfinite(known[i]) else phi * sizes_hw[i].max()
            fj = known[j] if np.isfinite(known[j]) else phi * sizes_hw[j].max()
            out += essential_inliers(a, b, sizes_hw[i], sizes_hw[j], fi, fj, max_error, seed)
        return out

    counts = [total(p) for p in PHI_GRID]
    at_guess = total(guess)
    k = int(np.argmax(counts))
    better = counts[k] - at_guess > 2.0 * np.sqrt(max(at_guess, 1))
    best = float(PHI_GRID[k])
    return FocalEstimate(best if better else None, best, counts, at_guess, len(use))
