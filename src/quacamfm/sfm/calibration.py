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

Where that curve is flat, the rotations can still decide (:func:`estimate_focal_ratio_cycles`):
a wrong focal length bends every relative rotation estimated from the matches, so the rotations
of three views, composed around their cycle, no longer close (``R_jk R_ij != R_ik``). For each
``phi`` of the grid the relative rotation of every pair is estimated (pycolmap LO-RANSAC on the
tangent Sampson error, 4 px); the score of ``phi`` is the median cycle error of the triplets
among the verified pairs. The estimate replaces the guess only when its cycles close (median
under ``max_cycle_deg``, 5 degrees: a few times the rotation noise of a verified pair) while the
guess's do not (median more than twice that): a configuration where the rotations do not
depend on the focal length closes at every ``phi`` and keeps the guess.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quacamfm.geometry.alignment import rotation_angle_deg
from quacamfm.matching import require

from .verify import ransac_options

__all__ = ["FocalEstimate", "essential_inliers", "estimate_focal_ratio",
           "estimate_focal_ratio_cycles", "relative_rotation", "PHI_GRID"]

#: the focal ratios tried
PHI_GRID = np.geomspace(0.45, 2.0, 15)


@dataclass
class FocalEstimate:
    """``phi``: the focal ratio to use (``None``: keep the guess); ``best_phi``: the grid value
    with the most E-inliers; ``inliers``: ``(len(PHI_GRID),)`` totals; ``at_guess``: the total
    at the guess; ``num_pairs``: pairs used; ``method``: what decided (``"essential"``,
    ``"cycles"``, or ``None`` when the guess is kept); ``cycle_deg``: ``(len(PHI_GRID),)``
    median cycle errors when the cycles were tried (else ``None``); ``num_triplets``: triplets
    used."""

    phi: float | None
    best_phi: float | None
    inliers: list[int]
    at_guess: int
    num_pairs: int
    method: str | None = None
    cycle_deg: list[float] | None = None
    num_triplets: int = 0


def _pinhole(pycolmap, hw: Sequence[float], f: float):
    h, w = hw
    cam = pycolmap.Camera.create_from_model_name(0, "SIMPLE_PINHOLE", float(f), int(w), int(h))
    cam.params = np.array([float(f), w / 2.0, h / 2.0])
    return cam


#: RANSAC trials per pair: verified pairs need about 200 at 50% inliers
_TRIALS = 2000


def relative_rotation(points_i: np.ndarray, points_j: np.ndarray, hw_i: Sequence[float],
                      hw_j: Sequence[float], focal_i: float, focal_j: float,
                      max_error: float = 4.0, seed: int = 0) -> np.ndarray | None:
    """``R_j_from_i`` (3, 3) of one pair with these focal lengths (principal points at the
    centres), or ``None`` when no pose is found."""
    pycolmap = require("pycolmap", extra="matching")
    res = pycolmap.estimate_relative_pose(
        _pinhole(pycolmap, hw_i, focal_i), np.asarray(points_i, np.float64),
        _pinhole(pycolmap, hw_j, focal_j), np.asarray(points_j, np.float64),
        ransac_options(max_error, seed, _TRIALS))
    if res is None:
        return None
    return np.asarray(res["cam2_from_cam1"].rotation.matrix(), dtype=np.float64)


def essential_inliers(points_i: np.ndarray, points_j: np.ndarray, hw_i: Sequence[float],
                      hw_j: Sequence[float], focal_i: float, focal_j: float,
                      max_error: float = 4.0, seed: int = 0) -> int:
    """E-inliers of one pair with these focal lengths (principal points at the centres)."""
    pycolmap = require("pycolmap", extra="matching")
    res = pycolmap.estimate_essential_matrix(np.asarray(points_i, np.float64),
                                             np.asarray(points_j, np.float64),
                                             _pinhole(pycolmap, hw_i, focal_i),
                                             _pinhole(pycolmap, hw_j, focal_j),
                                             ransac_options(max_error, seed, _TRIALS))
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
    return FocalEstimate(best if better else None, best, counts, at_guess, len(use),
                         "essential" if better else None)


def estimate_focal_ratio_cycles(pair_points: Sequence[tuple[int, int, np.ndarray, np.ndarray]],
                                sizes_hw: np.ndarray, known_focal: np.ndarray | None = None,
                                guess: float = 1.2, max_pairs: int = 15,
                                max_triplets: int = 20, max_cycle_deg: float = 5.0,
                                max_error: float = 4.0, seed: int = 0) -> FocalEstimate:
    """The shared focal ratio that closes the rotation cycles of view triplets (module
    docstring); ``phi`` is ``None`` (keep the guess) without a triplet or a clear decision.

    Args: as :func:`estimate_focal_ratio`; ``max_pairs`` pairs with the most matches form the
        triplets, at most ``max_triplets`` of them (those with the most matches).
    """
    sizes_hw = np.asarray(sizes_hw, dtype=np.float64).reshape(-1, 2)
    n = len(sizes_hw)
    known = np.full(n, np.nan) if known_focal is None else np.asarray(known_focal, np.float64)
    use = [p for p in sorted(pair_points, key=lambda p: -len(p[2]))[:max_pairs]
           if len(p[2]) >= 8]
    by_pair = {(min(i, j), max(i, j)): (i, j, a, b) for i, j, a, b in use}
    views = sorted({v for key in by_pair for v in key})
    triplets = [(sum(len(by_pair[q][2]) for q in ((i, j), (j, k), (i, k))), i, j, k)
                for i, j, k in itertools.combinations(views, 3)
                if (i, j) in by_pair and (j, k) in by_pair and (i, k) in by_pair]
    triplets = [tr[1:] for tr in sorted(triplets, reverse=True)[:max_triplets]]
    if not triplets:
        return FocalEstimate(None, None, [], 0, len(use), None, None, 0)
    needed = sorted({q for i, j, k in triplets for q in ((i, j), (j, k), (i, k))})
    # (pair, focal_i, focal_j) -> R_{q[1]} from R_{q[0]}: a pair whose two focal lengths are
    # known is estimated once, not once per phi (RANSAC is seeded: the same result)
    estimated: dict[tuple, np.ndarray | None] = {}

    def median_cycle(phi: float) -> float:
        rot: dict[tuple[int, int], np.ndarray | None] = {}
        for q in needed:
            i, j, a, b = by_pair[q]
            fi = known[i] if np.isfinite(known[i]) else phi * sizes_hw[i].max()
            fj = known[j] if np.isfinite(known[j]) else phi * sizes_hw[j].max()
            key = (q, float(fi), float(fj))
            if key not in estimated:
                R = relative_rotation(a, b, sizes_hw[i], sizes_hw[j], fi, fj, max_error, seed)
                if R is not None and (i, j) != q:  # stored the other way round
                    R = R.T
                estimated[key] = R
            rot[q] = estimated[key]
        errs = []
        for i, j, k in triplets:
            Rij, Rjk, Rik = rot[(i, j)], rot[(j, k)], rot[(i, k)]
            errs.append(180.0 if Rij is None or Rjk is None or Rik is None
                        else float(rotation_angle_deg(Rjk @ Rij @ Rik.T)))
        return float(np.median(errs))

    cycles = [median_cycle(p) for p in PHI_GRID]
    at_guess = median_cycle(guess)
    k = int(np.argmin(cycles))
    decided = cycles[k] <= max_cycle_deg and at_guess > 2.0 * max_cycle_deg
    best = float(PHI_GRID[k])
    return FocalEstimate(best if decided else None, best, [], 0, len(use),
                         "cycles" if decided else None, cycles, len(triplets))
