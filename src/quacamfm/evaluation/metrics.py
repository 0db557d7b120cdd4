"""Relative-pose metrics of the two published sparse-view protocols (pure torch, float64).

Inputs are the cameras of **one sample**: ``R_cam_from_world`` ``(N, 3, 3)`` and
``t_cam_from_world`` ``(N, 3)`` in OpenCV axes (``x_cam = R x_world + t``), predicted and true.
The two world frames may differ by any similarity, so only relative poses are compared.

PoseDiffusion / VGGT protocol (the paper's tables, see PROTOCOL.md):

* all unordered pairs ``i < j`` (row-major order of ``torch.triu_indices``);
* relative pose ``cam_j_from_cam_i``: ``R_ij = R_j R_i^T`` and ``t_ij = t_j - R_ij t_i`` (the
  column-vector form of PoseDiffusion's ``inverse(se3_i) @ se3_j``; ``t_ij`` is the centre of
  camera ``i`` seen from camera ``j``, up to sign). A world similarity
  ``y = s Q x + b`` leaves ``R_ij`` unchanged and multiplies ``t_ij`` by ``s > 0``;
* rotation error: geodesic angle of ``R_ij_pred R_ij_gt^T`` in degrees, ``[0, 180]``;
* translation error: angle between the directions of ``t_ij_pred`` and ``t_ij_gt``, folded
  ``min(a, 180 - a)`` into ``[0, 90]``;
* worst cases: a pair touching a camera that is not finite (NaN/inf prediction) or marked
  invalid (missing, not converged) gets 180 deg rotation and 90 deg translation error; a
  zero-length relative translation (predicted or true) gets 90 deg translation error;
* ``RRA@k`` / ``RTA@k``: percent of pairs with error strictly below ``k``;
* ``AUC@30``: ``mean over k = 1..30 of P(max(rot, trans) < k)``, times 100. This is the
  PoseDiffusion histogram formula (1-degree bins over ``[0, 30]``, cumulative sum, mean); the
  only difference is an error of exactly 30.0, which ``numpy.histogram`` puts in the closed
  last bin and which is not counted here (strict, like ``RRA@30``);
* pairs are pooled within a category and the reported number is the mean over categories.

RelPose++ / RayDiffusion protocol:

* rotation accuracy over all **ordered** pairs ``i != j`` with error ``< 15`` deg;
* camera-centre accuracy: the predicted centres are aligned to the true centres by a
  similarity (:func:`~quacamfm.geometry.alignment.umeyama`, reflection guarded), each error is
  divided by the scene scale (largest distance of a true centre from the true centroid) and is
  correct if ``< 0.1``. The similarity is fitted on the valid predicted cameras only; invalid
  or non-finite cameras get an infinite error. With fewer than two valid cameras nothing can be
  aligned and every camera counts as wrong. With exactly two valid cameras (``N = 2`` in
  RayDiffusion) a similarity maps two distinct points exactly onto two points, so centre
  accuracy is trivially 100 % (RayDiffusion's convention), unless the two predicted centres
  coincide (then the alignment collapses onto the true centroid and both errors equal the scene
  scale).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import torch

from quacamfm.geometry.alignment import umeyama
from quacamfm.geometry.cameras import camera_centres

__all__ = [
    "PD_THRESHOLDS",
    "pair_indices",
    "relative_poses",
    "rotation_angle_deg",
    "pairwise_errors",
    "accuracy",
    "auc",
    "camera_centre_errors",
    "summarize",
    "summarize_relpose",
    "chance_rra",
    "chance_rta",
    "chance_auc",
]

#: thresholds (degrees) reported for RRA / RTA in the PoseDiffusion protocol
PD_THRESHOLDS = (5, 15, 30)
_DT = torch.float64
WORST_ROT_DEG = 180.0
WORST_TRANS_DEG = 90.0
#: a relative translation shorter than this fraction of the sample's longest is "zero length"
_ZERO_REL = 1e-9


def _as64(x: Any, name: str, shape_tail: tuple[int, ...]) -> torch.Tensor:
    x = torch.as_tensor(x).detach().to("cpu", _DT)
    if x.ndim != 1 + len(shape_tail) or tuple(x.shape[1:]) != shape_tail:
        raise ValueError(f"{name} must have shape (N, {', '.join(map(str, shape_tail))}), "
                         f"got {tuple(x.shape)}")
    return x


def _check_inputs(R_pred, t_pred, R_gt, t_gt, valid):
    R_pred = _as64(R_pred, "R_pred", (3, 3))
    t_pred = _as64(t_pred, "t_pred", (3,))
    R_gt = _as64(R_gt, "R_gt", (3, 3))
    t_gt = _as64(t_gt, "t_gt", (3,))
    n = R_gt.shape[0]
    for name, v in (("R_pred", R_pred), ("t_pred", t_pred), ("t_gt", t_gt)):
        if v.shape[0] != n:
            raise ValueError(f"{name} has {v.shape[0]} cameras, R_gt has {n}")
    if not (torch.isfinite(R_gt).all() and torch.isfinite(t_gt).all()):
        raise ValueError("ground-truth poses (R_gt, t_gt) contain NaN or infinite values")
    finite = torch.isfinite(R_pred).flatten(1).all(1) & torch.isfinite(t_pred).all(1)
    if valid is None:
        valid = torch.ones(n, dtype=torch.bool)
    else:
        valid = torch.as_tensor(valid).to("cpu", torch.bool)
        if tuple(valid.shape) != (n,):
            raise ValueError(f"valid must have shape ({n},), got {tuple(valid.shape)}")
    valid = valid & finite
    # keep NaNs from leaking into the arithmetic; invalid cameras are overwritten later
    eye = torch.eye(3, dtype=_DT).expand(n, 3, 3)
    R_pred = torch.where(valid[:, None, None], R_pred, eye)
    t_pred = torch.where(valid[:, None], t_pred, torch.zeros_like(t_pred))
    return R_pred, t_pred, R_gt, t_gt, valid


def pair_indices(n: int, ordered: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
    """Camera index pairs ``(i (P,), j (P,))``: unordered ``i < j`` (row-major) or ordered
    ``i != j``. ``P = n (n - 1) / 2`` or ``n (n - 1)``."""
    if ordered:
        ii, jj = torch.meshgrid(torch.arange(n), torch.arange(n), indexing="ij")
        keep = ii != jj
        return ii[keep], jj[keep]
    idx = torch.triu_indices(n, n, offset=1)
    return idx[0], idx[1]


def relative_poses(
    R: torch.Tensor, t: torch.Tensor, i: torch.Tensor, j: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``cam_j_from_cam_i`` for each pair: ``R_ij = R_j R_i^T`` ``(P, 3, 3)`` and
    ``t_ij = t_j - R_ij t_i`` ``(P, 3)``, from ``cam_from_world`` ``R (N,3,3)``, ``t (N,3)``."""
    R_ij = R[j] @ R[i].transpose(-1, -2)
    t_ij = t[j] - (R_ij @ t[i][..., None])[..., 0]
    return R_ij, t_ij


def rotation_angle_deg(R: torch.Tensor) -> torch.Tensor:
    """Rotation angle in degrees ``[0, 180]`` of matrices ``(..., 3, 3)``.

    ``atan2(|axis part|, (trace - 1) / 2)``: accurate near 0 and near 180 (unlike ``acos``).
    """
    s = 0.5 * torch.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        dim=-1,
    ).norm(dim=-1)
    c = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    return torch.rad2deg(torch.atan2(s, c))


def _direction_angle_deg(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Unfolded angle (degrees) between rows of ``a`` and ``b`` ``(P, 3)`` via atan2 (stable)."""
    cross = torch.linalg.cross(a, b, dim=-1).norm(dim=-1)
    dot = (a * b).sum(-1)
    return torch.rad2deg(torch.atan2(cross, dot)), dot


def _zero_length(v: torch.Tensor) -> torch.Tensor:
    n = v.norm(dim=-1)
    if n.numel() == 0:
        return n.bool()
    return n <= _ZERO_REL * n.max().clamp_min(1e-300)


def pairwise_errors(
    R_pred: torch.Tensor,
    t_pred: torch.Tensor,
    R_gt: torch.Tensor,
    t_gt: torch.Tensor,
    valid: torch.Tensor | None = None,
    ordered: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Relative rotation and folded translation errors over camera pairs of one sample.

    Args:
        R_pred, t_pred: predicted ``cam_from_world`` ``(N, 3, 3)``, ``(N, 3)`` (OpenCV); may
            contain NaN/inf (those cameras count as worst case).
        R_gt, t_gt: true ``cam_from_world`` ``(N, 3, 3)``, ``(N, 3)``; must be finite.
        valid: optional ``(N,)`` bool; ``False`` marks a missing / failed camera.
        ordered: ``False`` (PoseDiffusion: pairs ``i < j``) or ``True`` (RelPose++: ``i != j``).

    Returns:
        ``(rot_err_deg (P,), trans_err_deg (P,))`` float64, rotation in ``[0, 180]``,
        translation folded into ``[0, 90]``; pairs in :func:`pair_indices` order.
    """
    R_pred, t_pred, R_gt, t_gt, valid = _check_inputs(R_pred, t_pred, R_gt, t_gt, valid)
    i, j = pair_indices(R_gt.shape[0], ordered=ordered)
    Rp, tp = relative_poses(R_pred, t_pred, i, j)
    Rg, tg = relative_poses(R_gt, t_gt, i, j)
    rot = rotation_angle_deg(Rp @ Rg.transpose(-1, -2))
    ang, _ = _direction_angle_deg(tp, tg)
    trans = torch.minimum(ang, 180.0 - ang)
    degenerate = _zero_length(tp) | _zero_length(tg)
    trans = torch.where(degenerate, torch.full_like(trans, WORST_TRANS_DEG), trans)
    ok = valid[i] & valid[j]
    rot = torch.where(ok, rot, torch.full_like(rot, WORST_ROT_DEG))
    trans = torch.where(ok, trans, torch.full_like(trans, WORST_TRANS_DEG))
    return rot, trans


def _flat(err: Any, name: str) -> torch.Tensor:
    err = torch.as_tensor(err, dtype=_DT).reshape(-1)
    if err.numel() == 0:
        raise ValueError(f"{name} is empty: no pairs to score")
    # NaN errors can only come from outside; treat as failures (NaN < k is False anyway)
    return err


def accuracy(err: Any, k: float) -> float:
    """Percent of errors strictly below ``k`` (NaN counts as a failure). ``err`` any shape."""
    err = _flat(err, "err")
    return float((err < k).to(_DT).mean() * 100.0)


def auc(rot_err: Any, trans_err: Any, max_threshold: int = 30) -> float:
    """PoseDiffusion AUC in percent: ``e = max(rot, trans)``, 1-degree bins over
    ``[0, max_threshold]``, fraction per bin, mean of the cumulative sum, times 100.

    Identical to ``100 * mean_{k=1..max_threshold} P(e < k)`` (bins ``[k-1, k)``; an error of
    exactly ``max_threshold`` is not counted, see the module docstring).
    """
    r = _flat(rot_err, "rot_err")
    t = _flat(trans_err, "trans_err")
    if r.shape != t.shape:
        raise ValueError(f"rot_err and trans_err differ in size: {r.numel()} vs {t.numel()}")
    if int(max_threshold) != max_threshold or max_threshold < 1:
        raise ValueError(f"max_threshold must be a positive integer, got {max_threshold}")
    e = torch.maximum(r, t)
    e = torch.where(torch.isnan(e), torch.full_like(e, math.inf), e)
    m = int(max_threshold)
    inside = (e >= 0) & (e < m)
    bins = torch.floor(e[inside]).long()
    hist = torch.bincount(bins, minlength=m).to(_DT) / e.numel()
    return float(torch.cumsum(hist, 0).mean() * 100.0)


def camera_centre_errors(
    R_pred: torch.Tensor,
    t_pred: torch.Tensor,
    R_gt: torch.Tensor,
    t_gt: torch.Tensor,
    valid: torch.Tensor | None = None,
) -> torch.Tensor:
    """RelPose++ camera-centre errors ``(N,)`` in units of the scene scale (correct if < 0.1).

    Centres ``C = -R^T t`` of the valid, finite predictions are aligned to the true centres by
    :func:`~quacamfm.geometry.alignment.umeyama`; the scene scale is the largest distance of a true
    centre from the true centroid (all ``N`` cameras). Invalid cameras get ``inf``; with fewer than
    two valid cameras every error is ``inf``. Raises ``ValueError`` if all true centres coincide
    (scale 0).
    """
    R_pred, t_pred, R_gt, t_gt, valid = _check_inputs(R_pred, t_pred, R_gt, t_gt, valid)
    c_gt = camera_centres(R_gt, t_gt)
    scale = (c_gt - c_gt.mean(0)).norm(dim=-1).max()
    if not scale > 0:
        raise ValueError("ground-truth camera centres all coincide: the scene scale is zero")
    err = torch.full((R_gt.shape[0],), math.inf, dtype=_DT)
    if int(valid.sum()) < 2:
        return err
    c_pred = camera_centres(R_pred[valid], t_pred[valid])
    s, R, t = umeyama(c_pred, c_gt[valid])
    aligned = s * c_pred @ R.T + t
    err[valid] = (aligned - c_gt[valid]).norm(dim=-1) / scale
    return err


# ------------------------------------------------------------------ aggregation
def _group(records: Iterable[Mapping[str, Any]], keys: tuple[str, ...]) -> dict[str, dict]:
    groups: dict[str, dict[str, list]] = {}
    for rec in records:
        for k in keys:
            if k not in rec:
                raise ValueError(f"record is missing '{k}' (has {sorted(rec)})")
        g = groups.setdefault(str(rec.get("category", "all")), {k: [] for k in keys} | {"n": 0})
        for k in keys:
            g[k].append(torch.as_tensor(rec[k], dtype=_DT).reshape(-1))
        g["n"] += 1
    if not groups:
        raise ValueError("no records to summarize")
    return {c: {k: (torch.cat(v) if k != "n" else v) for k, v in g.items()}
            for c, g in sorted(groups.items())}


def _mean_table(per_cat: dict[str, dict[str, float]], metric_keys: list[str]) -> dict[str, float]:
    return {k: sum(row[k] for row in per_cat.values()) / len(per_cat) for k in metric_keys}


def summarize(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """PoseDiffusion-protocol table from per-sample records.

    Each record is a mapping with ``rot_err_deg`` and ``trans_err_deg`` (``(P,)``) and an
    optional ``category`` (default ``"all"``). Pairs are pooled within a category.

    Returns ``{"per_category": {cat: {"RRA@5", "RRA@15", "RRA@30", "RTA@5", "RTA@15",
    "RTA@30", "AUC@30", "num_pairs", "num_samples"}}, "mean": {metric: mean over categories},
    "num_categories": int}``; metrics in percent.
    """
    groups = _group(records, ("rot_err_deg", "trans_err_deg"))
    keys = [f"RRA@{k}" for k in PD_THRESHOLDS] + [f"RTA@{k}" for k in PD_THRESHOLDS] + ["AUC@30"]
    per_cat: dict[str, dict[str, float]] = {}
    for cat, g in groups.items():
        r, t = g["rot_err_deg"], g["trans_err_deg"]
        if r.numel() == 0:
            raise ValueError(f"category '{cat}' has no camera pairs")
        row = {f"RRA@{k}": accuracy(r, k) for k in PD_THRESHOLDS}
        row |= {f"RTA@{k}": accuracy(t, k) for k in PD_THRESHOLDS}
        row["AUC@30"] = auc(r, t, 30)
        per_cat[cat] = row | {"num_pairs": int(r.numel()), "num_samples": g["n"]}
    return {"per_category": per_cat, "mean": _mean_table(per_cat, keys),
            "num_categories": len(per_cat)}


def summarize_relpose(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """RelPose++-protocol table: ``rot_err_deg`` over ordered pairs and ``centre_err`` per
    camera (scene-scale units) per record. Returns ``{"per_category": {cat: {"RotAcc@15",
    "CamCentreAcc@0.1", "num_pairs", "num_cameras", "num_samples"}}, "mean": ...,
    "num_categories"}`` in percent."""
    groups = _group(records, ("rot_err_deg", "centre_err"))
    keys = ["RotAcc@15", "CamCentreAcc@0.1"]
    per_cat: dict[str, dict[str, float]] = {}
    for cat, g in groups.items():
        r, c = g["rot_err_deg"], g["centre_err"]
        if r.numel() == 0 or c.numel() == 0:
            raise ValueError(f"category '{cat}' has no camera pairs")
        per_cat[cat] = {"RotAcc@15": accuracy(r, 15), "CamCentreAcc@0.1": accuracy(c, 0.1),
                        "num_pairs": int(r.numel()), "num_cameras": int(c.numel()),
                        "num_samples": g["n"]}
    return {"per_category": per_cat, "mean": _mean_table(per_cat, keys),
            "num_categories": len(per_cat)}


# ------------------------------------------------------------- chance levels
def chance_rra(k_deg: float) -> float:
    """Percent of pairs with relative rotation error < k for independent uniform rotations:
    the angle of a uniform rotation has CDF ``(a - sin a) / pi``."""
    a = math.radians(k_deg)
    return 100.0 * (a - math.sin(a)) / math.pi


def chance_rta(k_deg: float) -> float:
    """Percent of pairs with folded direction error < k for independent uniform directions:
    ``P(|cos| > cos k) = 1 - cos k`` (k <= 90)."""
    return 100.0 * (1.0 - math.cos(math.radians(min(k_deg, 90.0))))


def chance_auc(max_threshold: int = 30) -> float:
    """AUC@max_threshold (percent) for random poses (rotation and direction errors independent):
    ``mean_k P(rot < k) P(trans < k)``."""
    ks = range(1, int(max_threshold) + 1)
    return sum(chance_rra(k) * chance_rta(k) / 100.0 for k in ks) / len(ks)
