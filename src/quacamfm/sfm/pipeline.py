"""The geometry pipeline: matches -> COLMAP database -> two-view geometry -> mapping -> a pose
for every camera.

:func:`reconstruct` runs, in a temporary workspace that is always removed:

1. features and matches (a :class:`quacamfm.matching.Matcher`, or ones the caller computed),
   the pairs from :func:`quacamfm.matching.select_pairs` (all pairs for small N);
2. cameras: the caller's intrinsics (fixed), else EXIF focal lengths, else the guess
   ``focal_guess * longer side``; COLMAP groups images of one size and focal into one camera;
3. two-view verification (pycolmap); where no focal is known, a shared focal ratio from the
   essential-matrix inlier counts of the verified pairs when the data prefer one clearly, else
   from the rotation cycles of view triplets when they close clearly (:mod:`.calibration`),
   then verification again with it; where the intrinsics are trusted (given, EXIF or
   self-calibrated), the poses of ``UNCALIBRATED`` pairs are re-estimated with them
   (:func:`.verify.refit_uncalibrated`);
4. mapping (pycolmap incremental or global mapper; bundle adjustment refines estimated
   intrinsics);
5. cameras the mapper did not register: from two-view geometry with posed cameras
   (:func:`.placement.place_two_view`; with 2-3 views, where the mapper usually fails, this
   poses them all; the prior sets single-link baselines only where it agrees with the
   geometry), then from the prior poses aligned by a similarity
   (:func:`.placement.place_by_prior`).

Every camera carries its provenance (:class:`Provenance`), inlier count, 3-D point count and
reprojection error, so that a caller can show which poses to trust.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from quacamfm.matching import (
    DEFAULT_MATCHER,
    Features,
    Matcher,
    Matches,
    build_matcher,
    select_pairs,
)

from .calibration import FocalEstimate, estimate_focal_ratio, estimate_focal_ratio_cycles
from .mapping import camera_intrinsics, run_mapper
from .placement import place_by_prior, place_two_view, prior_agrees
from .result import Provenance, SfmOptions, SfmResult
from .verify import refit_uncalibrated, verify_pairs
from .workspace import CameraGuess, Workspace

__all__ = ["reconstruct"]


def _check_prior(prior: Any, n: int) -> tuple[np.ndarray, np.ndarray] | None:
    if prior is None:
        return None
    R = np.asarray(prior[0], dtype=np.float64)
    t = np.asarray(prior[1], dtype=np.float64)
    if R.shape != (n, 3, 3) or t.shape != (n, 3):
        raise ValueError(f"prior must be (R_cam_from_world (N={n}, 3, 3), t_cam_from_world "
                         f"(N, 3)), got {R.shape} and {t.shape}")
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        raise ValueError("prior poses contain NaN or infinite values")
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max()
    if err > 1e-3 or (np.linalg.det(R) < 0).any():
        raise ValueError(f"prior R_cam_from_world are not rotations (max |R^T R - I| = {err:.2g})")
    return R, t


def _self_calibrate(ws: Workspace, pairs: list, unknown: np.ndarray,
                    features: Sequence[Features], matches: dict[tuple[int, int], Matches],
                    opts: SfmOptions) -> FocalEstimate:
    """Shared focal ratio for the cameras in ``unknown`` (``phi`` None: keep the guess);
    updates the database cameras when found."""
    n = len(ws.names)
    hw = np.array([[ws.camera(k).height, ws.camera(k).width] for k in range(n)], np.float64)
    known = np.array([np.nan if unknown[k] else camera_intrinsics(ws.camera(k))[0].mean()
                      for k in range(n)])
    # all matches of the verified pairs: the F-inliers alone fit an E for almost any focal
    pts = []
    for p in sorted(pairs, key=lambda q: -q.num_inliers)[:10]:
        m = matches[(p.i, p.j)]
        pts.append((p.i, p.j, features[p.i].keypoints[m.idx_i], features[p.j].keypoints[m.idx_j]))
    est = estimate_focal_ratio(pts, hw, known, guess=opts.focal_guess,
                               max_error=opts.ransac_max_error, seed=opts.seed)
    if est.phi is None and opts.calibrate_by_cycles:  # a flat inlier curve: cycles decide
        cyc = estimate_focal_ratio_cycles(pts, hw, known, guess=opts.focal_guess,
                                          max_pairs=10, max_error=opts.ransac_max_error,
                                          seed=opts.seed)
        est = dataclasses.replace(est, phi=cyc.phi, method=cyc.method,
                                  cycle_deg=cyc.cycle_deg, num_triplets=cyc.num_triplets)
    if est.phi is None:
        return est
    done = set()
    for k in np.flatnonzero(unknown):
        cam = ws.camera(int(k))
        if cam.camera_id in done:
            continue
        params = np.asarray(cam.params, dtype=np.float64).copy()
        for i in cam.focal_length_idxs():
            params[i] = est.phi * hw[k].max()
        cam.params = params
        cam.has_prior_focal_length = True  # COLMAP then verifies pairs with E, not only F
        ws.db.update_camera(cam)
        done.add(cam.camera_id)
    return est


def reconstruct(
    images: Sequence[Any],
    matcher: str | Matcher | None = None,
    intrinsics: tuple[Any, Any] | None = None,
    prior: tuple[Any, Any] | None = None,
    options: SfmOptions | None = None,
    features: Sequence[Features] | None = None,
    matches: dict[tuple[int, int], Matches] | None = None,
) -> SfmResult:
    """A pose for every camera of ``images`` (module docstring).

    Args:
        images: N >= 2 image paths or arrays (``(H, W[, 3])`` uint8 / ``(3, H, W)`` float in
            [0, 1]); never modified, nothing is written next to them.
        matcher: a :class:`~quacamfm.matching.Matcher` or its name (default
            :data:`quacamfm.matching.DEFAULT_MATCHER`); unused when ``features`` and
            ``matches`` are given.
        intrinsics: ``(focal_px (N, 2), principal_px (N, 2))`` in full-resolution pixels, kept
            fixed (ground truth: only when the caller has it); ``None``: estimated.
        prior: ``(R_cam_from_world (N, 3, 3), t_cam_from_world (N, 3))`` prior poses (e.g. the
            flow's consensus), in any world frame and scale: they add pairs to match, set the
            baseline of single two-view links and place cameras geometry cannot connect.
        options: :class:`SfmOptions`.
        features, matches: precomputed features (N) and matches ``{(i, j): Matches}``
            (``i < j``), e.g. shared with the flow's geometric guidance.

    Returns:
        :class:`SfmResult` in input order. Without a prior, cameras that geometry cannot pose
        have ``valid = False`` and provenance ``"none"``.
    """
    opts = options or SfmOptions()
    if intrinsics is not None and opts.refine_intrinsics:
        opts = dataclasses.replace(opts, refine_intrinsics=False)  # given: kept fixed
    images = list(images)
    n = len(images)
    if n < 2:
        raise ValueError(f"reconstruct needs at least 2 images, got {n}")
    prior_np = _check_prior(prior, n)
    times: dict[str, float] = {}
    t0 = time.perf_counter()
    if features is None or matches is None:
        m = build_matcher(DEFAULT_MATCHER if matcher is None else matcher)
        if features is None:
            features = m.extract_all(images)
        times["extract_s"] = time.perf_counter() - t0
        if matches is None:
            pairs = select_pairs(features, None if prior_np is None else prior_np[0],
                                 opts.exhaustive_max, opts.neighbours, opts.prior_neighbours)
            matches = m.match_pairs(features, pairs)
        times["match_s"] = time.perf_counter() - t0 - times["extract_s"]
    if len(features) != n:
        raise ValueError(f"{len(features)} feature sets for {n} images")
    t1 = time.perf_counter()
    with Workspace(images, opts.camera_model, intrinsics, opts.focal_guess) as ws:
        ws.write_features(features)
        ws.write_matches(matches)
        geo = verify_pairs(ws, opts.min_inliers, opts.ransac_max_error, opts.num_threads,
                           opts.seed)
        source = list(ws.camera_source)
        unknown = np.array([s == CameraGuess.GUESS for s in source])
        phi, focal_est = None, None
        if opts.self_calibrate and unknown.any() and geo:
            focal_est = _self_calibrate(ws, geo, unknown, features, matches, opts)
            phi = focal_est.phi
            if phi is not None:
                source = ["self-calibrated" if u else s for s, u in zip(source, unknown,
                                                                          strict=True)]
                geo = verify_pairs(ws, opts.min_inliers, opts.ransac_max_error,
                                   opts.num_threads, opts.seed)
        dropped = 0
        if opts.drop_uncalibrated and not any(x == CameraGuess.GUESS for x in source):
            keep = []
            for p in geo:
                if p.config == "UNCALIBRATED":
                    ws.db.delete_two_view_geometry(ws.image_ids[p.i], ws.image_ids[p.j])
                    dropped += 1
                else:
                    keep.append(p)
            geo = keep
        refitted = 0
        if opts.refit_uncalibrated:
            trusted = [s != CameraGuess.GUESS for s in source]
            refitted = refit_uncalibrated(ws, geo, features, trusted, opts.ransac_max_error,
                                          opts.seed)
        times["verify_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        mapped = run_mapper(ws, opts)
        times["map_s"] = time.perf_counter() - t2
        hw = np.array([[ws.camera(k).height, ws.camera(k).width] for k in range(n)], float)
    R, t = mapped.R.copy(), mapped.t.copy()
    posed = mapped.registered.copy()
    provenance = [Provenance.GEOMETRY if r else Provenance.NONE for r in posed]
    credible = prior_np is not None and prior_agrees(R, posed, prior_np[0])
    for k in np.flatnonzero(place_two_view(R, t, posed, geo, prior_np if credible else None)):
        provenance[k] = Provenance.TWO_VIEW
    if prior_np is not None:
        for k in np.flatnonzero(place_by_prior(R, t, posed, *prior_np)):
            provenance[k] = Provenance.FLOW
    refined = opts.refine_intrinsics and intrinsics is None
    isrc = [s + ("+ba" if refined and mapped.registered[k] and s != CameraGuess.GIVEN else "")
            for k, s in enumerate(source)]
    inliers = np.zeros(n, dtype=np.int64)
    for p in geo:
        inliers[p.i] += p.num_inliers
        inliers[p.j] += p.num_inliers
    times["total_s"] = time.perf_counter() - t0
    info = {"times": times, "mapper": opts.mapper, "num_pairs_matched": len(matches),
            "num_pairs_verified": len(geo), "num_pairs_dropped_uncalibrated": dropped,
            "num_pairs_refitted": refitted,
            "num_models": mapped.num_models, "prior_agrees": credible,
            "num_points3D": mapped.num_points3D, "focal_ratio_self_calibrated": phi,
            "focal_estimate": None if focal_est is None else dataclasses.asdict(focal_est),
            "counts": None,
            "pairs": [{"i": p.i, "j": p.j, "config": p.config, "inliers": p.num_inliers,
                       "matches": len(matches.get((p.i, p.j), ())), "tri_angle_deg":
                       p.tri_angle_deg} for p in geo]}
    res = SfmResult(R, t, mapped.focal_px, mapped.principal_px, hw, posed.copy(), provenance,
                    isrc, inliers, mapped.num_points, mapped.reproj_error_px, info)
    res.info["counts"] = res.counts()
    return res
