"""Uncertainty from K pose hypotheses: a per-camera spread and a chosen (medoid) hypothesis.

Poses are OpenCV ``cam_from_world`` rotations. Each hypothesis may live in its own world frame
(the flow's canonical frame, a COLMAP frame, ...), so everything here is computed on **relative
rotations** ``R_ij = R_i R_j^T`` (camera j to camera i), which do not depend on the world frame.

* Distance between hypotheses k and l: the mean, over the unordered camera pairs ``i < j``, of
  the geodesic angle between ``R^k_ij`` and ``R^l_ij`` (degrees).
* Medoid: the hypothesis with the lowest mean distance to the other hypotheses (ties: the lowest
  index). It is the "medoid of K" chosen prediction; it needs no ground truth.
* Spread of camera i: the mean, over the K - 1 other hypotheses k and over the other cameras j,
  of the geodesic angle between ``R^k_ij`` and the medoid's ``R^m_ij`` (degrees). With K = 1 or
  N = 1 the spread is 0.

:func:`hypothesis_uncertainty` is the API; :func:`medoid_prediction` wraps a
:class:`~quacamfm.evaluation.predictors.Prediction`, :class:`MedoidPredictor` (registered as
``"medoid"``, spec ``medoid:INNER_SPEC``, e.g. ``medoid:quacamfm:RUN_DIR``) puts the medoid
first so the eval harness' ``"first"`` selection reports the medoid of K.

``python -m quacamfm.baselines.uncertainty --method quacamfm:RUN --dataset synthetic:ROOT`` prints
whether the spread predicts the error: the Spearman rank correlation between the per-camera
spread and the per-camera error of the medoid (mean relative-rotation error of that camera
against the ground truth over its pairs), overall, per category, and over the symmetric
categories listed in ``synth_meta.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = [
    "relative_rotations",
    "hypothesis_distances",
    "medoid_index",
    "hypothesis_uncertainty",
    "per_camera_rotation_error",
    "medoid_prediction",
    "MedoidPredictor",
    "spread_error_study",
]


def _angle_deg(cos: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(torch.arccos(cos.clamp(-1.0, 1.0)))


def relative_rotations(R: torch.Tensor) -> torch.Tensor:
    """``R (..., N, 3, 3)`` cam_from_world -> ``R_ij = R_i R_j^T``, shape ``(..., N, N, 3, 3)``."""
    return R[..., :, None, :, :] @ R[..., None, :, :, :].transpose(-1, -2)


def _rel_angle(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (degrees) between rotation stacks ``A`` and ``B`` of equal shape."""
    tr = (A * B).sum(dim=(-1, -2))  # trace(A^T B)
    return _angle_deg((tr - 1.0) / 2.0)


def _check(R: torch.Tensor, t: torch.Tensor | None) -> torch.Tensor:
    R = torch.as_tensor(R)
    if R.ndim != 4 or R.shape[-2:] != (3, 3) or R.shape[0] < 1 or R.shape[1] < 1:
        raise ValueError(f"R must have shape (K, N, 3, 3) with K, N >= 1, got {tuple(R.shape)}")
    if t is not None:
        t = torch.as_tensor(t)
        if tuple(t.shape) != (R.shape[0], R.shape[1], 3):
            raise ValueError(
                f"t must have shape ({R.shape[0]}, {R.shape[1]}, 3) like R, got {tuple(t.shape)}"
            )
    R = R.to(torch.float64)
    if not torch.isfinite(R).all():
        raise ValueError("R contains non-finite values")
    return R


def hypothesis_distances(R: torch.Tensor) -> torch.Tensor:
    """``R (K, N, 3, 3)`` -> ``(K, K)`` mean relative-rotation angle (degrees) over the pairs
    ``i < j`` between every two hypotheses (0 on the diagonal; all 0 when N = 1)."""
    R = _check(R, None)
    K, N = R.shape[:2]
    if N < 2:
        return torch.zeros(K, K, dtype=torch.float64)
    rel = relative_rotations(R)  # (K, N, N, 3, 3)
    ang = _rel_angle(rel[:, None], rel[None, :])  # (K, K, N, N)
    iu = torch.triu_indices(N, N, offset=1)
    return ang[:, :, iu[0], iu[1]].mean(-1)


def medoid_index(D: torch.Tensor) -> int:
    """Medoid of a ``(K, K)`` distance matrix: the row with the lowest sum (ties: the lowest
    index, as ``argmin`` returns the first minimum)."""
    return int(torch.argmin(D.sum(1)))


def hypothesis_uncertainty(
    R: torch.Tensor, t: torch.Tensor | None = None
) -> tuple[int, torch.Tensor]:
    """Medoid hypothesis and per-camera spread (see the module docstring).

    Args:
        R: ``(K, N, 3, 3)`` cam_from_world rotations of K hypotheses of the same N cameras.
        t: ``(K, N, 3)`` translations; only checked for shape (the distances use rotations,
            which are free of the translation scale ambiguity). May be ``None``.

    Returns:
        ``(medoid_index, spread_deg)`` with ``spread_deg`` a float64 ``(N,)`` tensor (degrees).
    """
    R = _check(R, t)
    K, N = R.shape[:2]
    if K == 1 or N == 1:
        return 0, torch.zeros(N, dtype=torch.float64)
    D = hypothesis_distances(R)
    medoid = medoid_index(D)
    rel = relative_rotations(R)
    ang = _rel_angle(rel, rel[medoid][None].expand_as(rel))  # (K, N, N), diagonal 0
    others = [k for k in range(K) if k != medoid]
    spread = ang[others].sum(-1).mean(0) / (N - 1)  # mean over j != i, then over k != medoid
    return medoid, spread


def per_camera_rotation_error(R_pred: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """``(N, 3, 3)`` predicted and true cam_from_world -> ``(N,)`` mean over j != i of the
    relative-rotation error of the pair (i, j), degrees (world-frame invariant)."""
    R_pred = torch.as_tensor(R_pred, dtype=torch.float64)
    R_gt = torch.as_tensor(R_gt, dtype=torch.float64)
    if R_pred.shape != R_gt.shape or R_pred.ndim != 3 or R_pred.shape[-2:] != (3, 3):
        raise ValueError(f"R_pred and R_gt must both be (N, 3, 3), got {tuple(R_pred.shape)} "
                         f"and {tuple(R_gt.shape)}")
    N = R_pred.shape[0]
    if N < 2:
        return torch.zeros(N, dtype=torch.float64)
    ang = _rel_angle(relative_rotations(R_pred), relative_rotations(R_gt))
    return ang.sum(-1) / (N - 1)


def medoid_prediction(pred: Any) -> tuple[Any, torch.Tensor]:
    """A :class:`~quacamfm.evaluation.predictors.Prediction` with the medoid moved to index 0
    (the other hypotheses keep their order) and ``extra["medoid_index"]``, ``extra["spread_deg"]``
    (list of N floats). Invalid cameras (``valid=False``) are kept as they are; the distances
    are computed on the hypotheses' rotations with non-finite entries replaced by identity."""
    from quacamfm.evaluation.predictors import Prediction

    R = pred.R_cam_from_world
    finite = torch.isfinite(R).flatten(2).all(-1)
    Rc = torch.where(finite[..., None, None], R, torch.eye(3, dtype=R.dtype).expand_as(R))
    medoid, spread = hypothesis_uncertainty(Rc, None)
    order = [medoid] + [k for k in range(R.shape[0]) if k != medoid]
    extra = dict(pred.extra) | {"medoid_index": medoid, "spread_deg": spread.tolist()}
    out = Prediction(R[order], pred.t_cam_from_world[order], pred.valid[order], extra)
    return out, spread


try:  # the evaluation package is optional for the pure functions above
    from quacamfm.evaluation.predictors import WrappingPredictor

    class MedoidPredictor(WrappingPredictor):
        """Wraps another predictor: asks it for K hypotheses and returns them with the medoid
        first, so the harness' ``"first"`` selection is the medoid of K."""

        method = "medoid"

        def transform(self, pred):
            return medoid_prediction(pred)[0]

except ImportError:  # pragma: no cover
    MedoidPredictor = None


# ------------------------------------------------------------------ spread vs error study
def _spearman(x: list[float], y: list[float]) -> float | None:
    from scipy.stats import spearmanr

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
    from quacamfm.data.datasets import build_dataset, items_per_category, parse_dataset_spec
    from quacamfm.evaluation.predictors import build_predictor
    from quacamfm.evaluation.runner import sample_seed

    if num_hypotheses < 2:
        raise ValueError(f"the spread needs num_hypotheses >= 2, got {num_hypotheses}")
    pred = build_predictor(method, device=device, steps=steps)
    ds = build_dataset(dataset, "test", num_frames, image_size=pred.image_size or 224,
                       load_images=pred.needs_images, seed=seed)
    spec = parse_dataset_spec(dataset)
    symmetric: list[str] = []
    meta = Path(spec.root) / "synth_meta.json"
    if meta.is_file():
        symmetric = [str(c) for c in json.loads(meta.read_text()).get("symmetric_categories", [])]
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m quacamfm.baselines.uncertainty",
        description="Does the spread of K hypotheses predict the per-camera error? (Spearman)")
    ap.add_argument("--method", required=True, help="method spec, e.g. quacamfm:RUN_DIR")
    ap.add_argument("--dataset", required=True, help="dataset spec, e.g. synthetic:ROOT:all")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--k", type=int, default=8, help="hypotheses per item")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-sequences", type=int, default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--json", default=None, help="also write the result to this file")
    a = ap.parse_args(argv)
    res = spread_error_study(a.method, a.dataset, a.frames, a.k, a.seed, a.steps,
                             a.max_sequences, a.device)
    text = json.dumps(res, indent=2)
    print(text)
    if a.json:
        from quacamfm.utils import atomic_write_text

        atomic_write_text(a.json, text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
