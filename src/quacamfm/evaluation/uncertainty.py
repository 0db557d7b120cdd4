"""Does the spread of K hypotheses predict the per-camera error? (``quacamfm spread``)

:func:`spread_error_study` runs a method with K hypotheses on a dataset (the eval harness' specs
and item seeds) and reports the Spearman rank correlation between each camera's spread around
the medoid (:func:`quacamfm.inference.uncertainty.hypothesis_uncertainty`) and that camera's
error in the medoid (mean relative-rotation error against the ground truth over its pairs),
overall, per category and over the symmetric categories listed in ``synth_meta.json``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.stats import spearmanr

from quacamfm.data.datasets import build_dataset, items_per_category, parse_dataset_spec
from quacamfm.inference.uncertainty import hypothesis_uncertainty, per_camera_rotation_error
from quacamfm.methods import build_predictor
from quacamfm.utils import read_json

from .runner import sample_seed

__all__ = ["spread_error_study"]


def _spearman(x: list[float], y: list[float]) -> float | None:
    if len(x) < 3 or np.std(x) == 0 or np.std(y) == 0:
        return None
    r = float(spearmanr(x, y).statistic)
    return r if math.isfinite(r) else None


def spread_error_study(
    method: str, dataset: str, num_frames: int = 10, num_hypotheses: int = 8, seed: int = 0,
    steps: int = 30, max_sequences: int | None = None, device: str = "cpu",
) -> dict[str, Any]:
    """Run ``method`` on ``dataset`` (eval-harness specs) with K hypotheses and correlate the
    per-camera spread with the per-camera error of the medoid (Spearman). Reference cameras
    are included (their relative rotations are as uncertain as any other's). Returns
    ``{"overall", "per_category", "symmetric", "first_vs_medoid", ...}``."""
    if num_hypotheses < 2:
        raise ValueError(f"--hypotheses: the spread needs K >= 2 hypotheses, got "
                         f"{num_hypotheses}")
    pred = build_predictor(method, device=device, steps=steps)
    ds = build_dataset(dataset, "test", num_frames, image_size=pred.image_size or 224,
                       load_images=pred.needs_images, seed=seed)
    spec = parse_dataset_spec(dataset)
    symmetric: list[str] = []
    meta = Path(spec.root) / "synth_meta.json"
    if meta.is_file():
        symmetric = [str(c) for c in read_json(meta).get("symmetric_categories", [])]
    spreads: dict[str, list[float]] = {}
    errors: dict[str, list[float]] = {}
    err_first, err_medoid = [], []
    for i in items_per_category(ds, max_sequences):
        item = ds[i]
        g = torch.Generator().manual_seed(sample_seed(seed, num_frames, i))
        p = pred.predict(item, num_hypotheses, g)
        m, spread = hypothesis_uncertainty(p.R_cam_from_world, p.t_cam_from_world)
        R_gt = torch.as_tensor(item["R_cam_from_world"])
        err = per_camera_rotation_error(p.R_cam_from_world[m], R_gt)
        cat = str(item.get("category", "all"))
        spreads.setdefault(cat, []).extend(spread.tolist())
        errors.setdefault(cat, []).extend(err.tolist())
        err_medoid.append(float(err.mean()))
        err_first.append(float(per_camera_rotation_error(p.R_cam_from_world[0], R_gt).mean()))
    all_s = [v for c in spreads for v in spreads[c]]
    all_e = [v for c in errors for v in errors[c]]
    sym_s = [v for c in spreads if c in symmetric for v in spreads[c]]
    sym_e = [v for c in errors if c in symmetric for v in errors[c]]
    return {
        "method": method, "dataset": dataset, "num_frames": num_frames,
        "num_hypotheses": num_hypotheses, "num_items": len(err_first),
        "overall": {"spearman": _spearman(all_s, all_e), "num_cameras": len(all_s)},
        "symmetric": {"categories": symmetric, "spearman": _spearman(sym_s, sym_e),
                      "num_cameras": len(sym_s)},
        "per_category": {c: {"spearman": _spearman(spreads[c], errors[c]),
                             "mean_spread_deg": float(np.mean(spreads[c])),
                             "mean_error_deg": float(np.mean(errors[c])),
                             "symmetric": c in symmetric} for c in sorted(spreads)},
        "first_vs_medoid": {"mean_rot_err_first_deg": float(np.mean(err_first)),
                            "mean_rot_err_medoid_deg": float(np.mean(err_medoid))},
    }
