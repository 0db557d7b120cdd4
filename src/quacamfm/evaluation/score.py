"""Score camera predictions against ground truth, whatever produced them.

Both inputs are :class:`quacamfm.io.NamedCameras` (``names`` + ``Cameras``, ``cam_from_world``
in OpenCV axes), read from any supported file by ``quacamfm.io.read_cameras``. Cameras are
matched **by image name**; the ground truth's order is the camera order of the sample.

Fairness rules (never a silently higher score):

* an image of the ground truth missing from the prediction counts as a failure (its pairs get
  the worst errors: 180 deg rotation, 90 deg translation; its centre error is infinite);
* a predicted pose with NaN/inf values, or a rotation that is not a rotation
  (``max |R^T R - I| > 1e-3`` or ``det R < 0``), counts as a failure in the same way;
* names in the prediction that the ground truth lacks are reported and ignored;
* a ground truth with fewer than two cameras has no pairs: the result says so and every metric
  is 0 (a failure), never a crash.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from quacamfm.io import read_cameras

from . import metrics
from .protocols import Protocol, aggregate, evaluate_sample, get_protocol

__all__ = ["match_by_name", "score_named", "score_files", "format_table", "ORTHO_TOL"]

#: a predicted rotation farther than this from orthonormal counts as a failed camera
ORTHO_TOL = 1e-3
_PD_KEYS = [f"RRA@{k}" for k in metrics.PD_THRESHOLDS] + [
    f"RTA@{k}" for k in metrics.PD_THRESHOLDS] + ["AUC@30"]
_RP_KEYS = ["RotAcc@15", "CamCentreAcc@0.1"]


def _protocols(protocol: str) -> list[Protocol]:
    if str(protocol).lower() == "both":
        return [Protocol.POSEDIFFUSION, Protocol.RELPOSE]
    return [get_protocol(protocol)]


def match_by_name(pred: Any, gt: Any) -> dict[str, Any]:
    """Put the predicted poses in the ground truth's camera order.

    Args:
        pred, gt: objects with ``names`` (list of str) and ``cameras`` (:class:`Cameras`).

    Returns:
        ``{"R_pred" (N,3,3), "t_pred" (N,3), "R_gt" (N,3,3), "t_gt" (N,3), "valid" (N,) bool,
        "names" (gt order), "missing", "unknown", "bad"}``; float64. ``missing``: gt names not
        predicted; ``unknown``: predicted names not in gt (ignored); ``bad``: predicted but
        non-finite or not a rotation. Missing and bad cameras have ``valid = False``.
    """
    gt_names = [str(n) for n in gt.names]
    pred_names = [str(n) for n in pred.names]
    for label, names in (("ground truth", gt_names), ("prediction", pred_names)):
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"{label}: image names appear more than once: {dup[:5]}")
    R_gt = gt.cameras.R_cam_from_world.detach().to("cpu", torch.float64).reshape(-1, 3, 3)
    t_gt = gt.cameras.t_cam_from_world.detach().to("cpu", torch.float64).reshape(-1, 3)
    for k, name in enumerate(gt_names):
        if not (torch.isfinite(R_gt[k]).all() and torch.isfinite(t_gt[k]).all()):
            raise ValueError(f"ground truth: image {name!r} has a NaN or infinite pose")
    R_p_all = pred.cameras.R_cam_from_world.detach().to("cpu", torch.float64).reshape(-1, 3, 3)
    t_p_all = pred.cameras.t_cam_from_world.detach().to("cpu", torch.float64).reshape(-1, 3)
    index = {n: k for k, n in enumerate(pred_names)}
    n = len(gt_names)
    R_pred = torch.eye(3, dtype=torch.float64).repeat(n, 1, 1)
    t_pred = torch.zeros(n, 3, dtype=torch.float64)
    valid = torch.zeros(n, dtype=torch.bool)
    missing, bad = [], []
    eye = torch.eye(3, dtype=torch.float64)
    for k, name in enumerate(gt_names):
        if name not in index:
            missing.append(name)
            continue
        R, t = R_p_all[index[name]], t_p_all[index[name]]
        ok = bool(torch.isfinite(R).all() and torch.isfinite(t).all())
        if ok:
            ok = (R.T @ R - eye).abs().max().item() <= ORTHO_TOL and torch.det(R).item() > 0
        if not ok:
            bad.append(name)
            continue
        R_pred[k], t_pred[k], valid[k] = R, t, True
    gt_set = set(gt_names)
    unknown = [p for p in pred_names if p not in gt_set]
    return {"R_pred": R_pred, "t_pred": t_pred, "R_gt": R_gt, "t_gt": t_gt, "valid": valid,
            "names": gt_names, "missing": missing, "unknown": unknown, "bad": bad}


def _zero_table(keys: list[str]) -> dict[str, float]:
    return {k: 0.0 for k in keys}


def score_named(pred: Any, gt: Any, protocol: str = "both", category: str = "all"
                ) -> dict[str, Any]:
    """Score ``pred`` against ``gt`` (both ``NamedCameras``-like) as one sample.

    Args:
        protocol: ``"both"``, ``"posediffusion"`` or ``"relpose"``.
        category: label stored in the result.

    Returns a JSON-ready dict: ``num_gt``, ``num_pred``, ``num_matched``, ``missing``,
    ``unknown``, ``bad``, ``warnings`` (list of str), and per protocol
    ``{"metrics": {name: percent}, "num_pairs": int, ...}``; the posediffusion entry also has
    ``pairs`` (per-pair errors with image names), the relpose entry ``centre_err`` per image.
    """
    protos = _protocols(protocol)
    m = match_by_name(pred, gt)
    n = len(m["names"])
    warnings: list[str] = []
    if m["unknown"]:
        warnings.append(f"{len(m['unknown'])} predicted image(s) not in the ground truth were "
                        f"ignored: {m['unknown'][:5]}{' ...' if len(m['unknown']) > 5 else ''}")
    if m["missing"]:
        warnings.append(f"{len(m['missing'])} ground-truth image(s) missing from the prediction "
                        f"count as failures: {m['missing'][:5]}"
                        f"{' ...' if len(m['missing']) > 5 else ''}")
    if m["bad"]:
        warnings.append(f"{len(m['bad'])} predicted pose(s) are NaN/infinite or not rotations and "
                        f"count as failures: {m['bad'][:5]}")
    n_ok = int(m["valid"].sum())
    if n < 2:
        warnings.append(f"the ground truth has {n} camera(s): no camera pairs to score; "
                        "every metric is 0")
    elif n_ok == 0:
        warnings.append("no ground-truth image has a usable prediction (no overlap of names): "
                        "every camera counts as a failure")
    elif n_ok == 1:
        warnings.append("only one ground-truth image has a usable prediction: no pair of "
                        "predicted cameras, every pair counts as a failure")
    out: dict[str, Any] = {
        "category": category, "num_gt": n, "num_pred": len(pred.names), "num_matched": n_ok,
        "missing": m["missing"], "unknown": m["unknown"], "bad": m["bad"], "warnings": warnings,
    }
    pose_pred = (m["R_pred"], m["t_pred"])
    pose_gt = (m["R_gt"], m["t_gt"])
    for p in protos:
        keys = _PD_KEYS if p is Protocol.POSEDIFFUSION else _RP_KEYS
        if n < 2:
            out[p.value] = {"metrics": _zero_table(keys), "num_pairs": 0}
            continue
        try:
            rec = evaluate_sample(p, pose_pred, pose_gt, valid=m["valid"], category=category)
        except ValueError as exc:  # e.g. all true centres coincide (no scene scale)
            warnings.append(f"{p.value}: {exc}")
            out[p.value] = {"metrics": {k: None for k in keys}, "num_pairs": 0}
            continue
        table = aggregate(p, [rec])["mean"]
        entry: dict[str, Any] = {"metrics": table, "num_pairs": int(rec["rot_err_deg"].numel())}
        names = m["names"]
        if p is Protocol.POSEDIFFUSION:
            i, j = metrics.pair_indices(n)
            entry["pairs"] = [
                {"i": names[a], "j": names[b], "rot_err_deg": float(r), "trans_err_deg": float(t)}
                for a, b, r, t in zip(i.tolist(), j.tolist(), rec["rot_err_deg"].tolist(),
                                      rec["trans_err_deg"].tolist(), strict=True)
            ]
        else:
            entry["centre_err"] = {
                nm: (float(e) if math.isfinite(e) else None)
                for nm, e in zip(names, rec["centre_err"].tolist(), strict=True)
            }
        out[p.value] = entry
    return out


def score_files(pred_path: str | Path, gt_path: str | Path, protocol: str = "both"
                ) -> dict[str, Any]:
    """Read both files with ``quacamfm.io.read_cameras`` and :func:`score_named` them."""
    for label, path in (("prediction", pred_path), ("ground truth", gt_path)):
        if not Path(path).exists():
            raise FileNotFoundError(f"{label} file not found: {path}")
    gt = read_cameras(gt_path)
    pred = read_cameras(pred_path)
    out = score_named(pred, gt, protocol=protocol)
    return {"pred": str(pred_path), "gt": str(gt_path)} | out


def format_table(result: dict[str, Any]) -> str:
    """A small text table of :func:`score_named` output (metrics in percent)."""
    lines = [f"cameras: {result['num_gt']} in ground truth, {result['num_pred']} predicted, "
             f"{result['num_matched']} matched and usable"]
    lines += [f"warning: {w}" for w in result["warnings"]]
    for p, title in ((Protocol.POSEDIFFUSION, "PoseDiffusion/VGGT protocol"),
                     (Protocol.RELPOSE, "RelPose++/RayDiffusion protocol")):
        if p.value not in result:
            continue
        entry = result[p.value]
        keys = list(entry["metrics"])
        vals = ["n/a" if entry["metrics"][k] is None else f"{entry['metrics'][k]:.1f}"
                for k in keys]
        w = [max(len(k), len(v)) for k, v in zip(keys, vals, strict=True)]
        lines.append(f"{title} ({entry['num_pairs']} pairs)")
        lines.append("  " + "  ".join(k.rjust(x) for k, x in zip(keys, w, strict=True)))
        lines.append("  " + "  ".join(v.rjust(x) for v, x in zip(vals, w, strict=True)))
    return "\n".join(lines)
