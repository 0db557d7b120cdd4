"""The ``sfm-<matcher>[+flow]`` runs of ``real_photos_sfm.py``, with features and matches cached.

A photo's features and a pair's matches do not depend on the draw, so each is computed once
per matcher and reused; the CPU and wall seconds measured when it was computed are charged to
every run that uses it (what the run would cost alone).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from quacamfm.matching import build_matcher, select_pairs
from quacamfm.sfm import SfmOptions, reconstruct

_MATCHERS: dict[str, Any] = {}
_FEATURES: dict[tuple[str, str], tuple[Any, float, float]] = {}
_MATCHES: dict[tuple[str, str, str], tuple[Any, float, float]] = {}


#: optional folder where features and matches (with their measured seconds) persist between
#: runs of the benchmark (``--cache-dir``); never inside the photo folders
CACHE_DIR: Path | None = None


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - c0, time.perf_counter() - w0


def _cached(memo: dict, key: tuple, fn: Callable[[], Any]) -> tuple[Any, float, float]:
    if key in memo:
        return memo[key]
    path = None
    if CACHE_DIR is not None:
        path = CACHE_DIR / (hashlib.sha1(repr(key).encode()).hexdigest() + ".pkl")
        if path.is_file():
            memo[key] = pickle.loads(path.read_bytes())
            return memo[key]
    memo[key] = _timed(fn)
    if path is not None:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_bytes(pickle.dumps(memo[key]))
        os.replace(tmp, path)
    return memo[key]


def sfm_method(name: str, with_prior: bool, flow: Callable[[dict], dict],
               options: SfmOptions | None = None) -> Callable[[dict], dict]:
    """A method of the benchmark: ``run(sub_item) -> {"R", "t", "valid", "cpu_s", "wall_s",
    "info"}``."""
    opts = options or SfmOptions()

    def run(sub: dict[str, Any]) -> dict[str, Any]:
        if name not in _MATCHERS:
            _MATCHERS[name] = build_matcher(name)
        m = _MATCHERS[name]
        # the cache key names the matcher's settings, so other settings recompute
        name_key = repr(m.describe())
        paths = [str(p) for p in sub["paths"]]
        cpu = wall = 0.0
        feats = []
        for p in paths:
            f, c, w = _cached(_FEATURES, (name_key, p, "features"), lambda p=p: m.extract(p))
            feats.append(f)
            cpu, wall = cpu + c, wall + w
        prior = None
        if with_prior:
            fl = flow(sub)
            prior = (fl["R"], fl["t"])
            cpu, wall = cpu + fl["cpu_s"], wall + fl["wall_s"]
        pairs, c, w = _timed(lambda: select_pairs(
            feats, None if prior is None else prior[0], opts.exhaustive_max, opts.neighbours,
            opts.prior_neighbours))
        cpu, wall = cpu + c, wall + w
        matches = {}
        for i, j in pairs:
            matches[(i, j)], c, w = _cached(_MATCHES, (name_key, paths[i], paths[j]),
                                            lambda i=i, j=j: m.match(feats[i], feats[j]))
            cpu, wall = cpu + c, wall + w
        res, c, w = _timed(lambda: reconstruct(paths, features=feats, matches=matches,
                                               prior=prior, options=opts))
        cpu, wall = cpu + c, wall + w
        info = {"counts": res.counts(), "pairs_matched": len(pairs),
                "pairs_verified": res.info["num_pairs_verified"],
                "num_models": res.info["num_models"],
                "focal_ratio": [float(v) for v in
                                res.focal_px[:, 0] / np.max(res.image_hw, axis=1)],
                "intrinsics": res.intrinsics_source,
                "provenance": res.provenance}
        return {"R": res.R_cam_from_world, "t": res.t_cam_from_world, "valid": res.valid,
                "cpu_s": cpu, "wall_s": wall, "info": info}

    return run
