"""The evaluation harness: methods x frame counts x protocols on one test set.

:func:`run_eval` evaluates every method on **the same** test items (the dataset's protocol
sampling with seed ``seed``, default 0) and, per item, the same hypothesis generator seed
(derived from ``(seed, N, item index)``, independent of the method and of the order in which
methods run). For each method and ``N`` it reports

* ``"first"``: the first of the K hypotheses (what a user gets without ground truth);
* ``"best_of_k_oracle"`` (only when ``K > 1``): the hypothesis with the lowest mean pairwise
  relative rotation error against the ground truth -- an **oracle selection** that needs the
  ground truth, reported only to measure the spread of the samples.

Tables come from :func:`quacamfm.evaluation.protocols.aggregate`: pairs pooled per category,
then the mean over categories.

Test sets are dataset specs (``KIND:ROOT[:CATEGORIES]``, e.g. ``synthetic:ROOT:seen``,
``co3d:ROOT:unseen``, ``re10k:ROOT``, ``photos:FOLDER``; see :mod:`quacamfm.data.datasets`),
built with ``split="test"``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.data.datasets import DatasetSpec, build_dataset, items_per_category
from quacamfm.flow import check_prior_scale
from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.inference.predictor import Prediction, Predictor
from quacamfm.methods import build_predictor

from . import metrics
from .protocols import aggregate, evaluate_sample, get_protocol
from .report import write_report

__all__ = [
    "parse_frames",
    "sample_seed",
    "select_best_hypothesis",
    "evaluate_predictor",
    "run_eval",
    "SELECTIONS",
]

log = logging.getLogger(__name__)

#: selection keys in the results, in table order
SELECTIONS = ("first", "best_of_k_oracle")


def parse_frames(frames: int | str | Sequence[int]) -> list[int]:
    """``10`` / ``"10"`` / ``"3:20"`` (inclusive range) / ``"5,10,20"`` / ``[5, 10]`` -> list."""
    if isinstance(frames, int):
        out = [frames]
    elif isinstance(frames, str):
        s = frames.strip()
        try:
            if ":" in s:
                lo, hi = (int(v) for v in s.split(":"))
                if lo > hi:
                    raise ValueError(f"frame range A:B needs A <= B, got {frames!r}")
                out = list(range(lo, hi + 1))
            else:
                out = [int(v) for v in s.split(",") if v.strip()]
        except ValueError as exc:
            if "A <= B" in str(exc):
                raise
            raise ValueError(f"frames must be N, A:B or N1,N2,..., got {frames!r}") from None
    else:
        out = [int(v) for v in frames]
    if not out or any(n < 2 for n in out):
        raise ValueError(f"frame counts must be >= 2 (pairs are scored), got {frames!r}")
    return sorted(dict.fromkeys(out))


def sample_seed(seed: int, num_frames: int, index: int) -> int:
    """Seed of the hypothesis generator of item ``index`` at ``N`` frames (method independent)."""
    ss = np.random.SeedSequence([int(seed), int(num_frames), int(index)])
    return int(ss.generate_state(1)[0])


# ------------------------------------------------------------------ scoring
def select_best_hypothesis(pred: Prediction, R_gt: torch.Tensor, t_gt: torch.Tensor) -> int:
    """Index of the hypothesis with the lowest mean pairwise rotation error (unordered pairs)
    against the ground truth ``R_gt (N,3,3)``, ``t_gt (N,3)``: an oracle selection."""
    errs = []
    for k in range(pred.num_hypotheses):
        rot, _ = metrics.pairwise_errors(pred.R_cam_from_world[k], pred.t_cam_from_world[k],
                                         R_gt, t_gt, valid=pred.valid[k])
        errs.append(float(rot.mean()))
    return int(np.argmin(errs))


def evaluate_predictor(
    predictor: Predictor,
    dataset: Any,
    num_frames: int,
    num_hypotheses: int = 1,
    seed: int = 0,
    protocols: Sequence[str] = ("posediffusion", "relpose"),
    indices: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Score one predictor on the items of ``dataset``.

    Returns ``{"tables": {selection: {protocol: aggregate table}}, "samples": [per-item
    summary], "timing": {...}}``.
    """
    protos = [get_protocol(p).value for p in protocols]
    selections = ["first"] + (["best_of_k_oracle"] if num_hypotheses > 1 else [])
    records = {s: {p: [] for p in protos} for s in selections}
    samples, times = [], {"backbone": [], "flow": [], "total": []}
    idx = list(range(len(dataset))) if indices is None else list(indices)
    if not idx:
        raise ValueError("the dataset has no test items to evaluate")
    for i in idx:
        item = dataset[i]
        R_gt = torch.as_tensor(item["R_cam_from_world"], dtype=torch.float64)
        t_gt = torch.as_tensor(item["t_cam_from_world"], dtype=torch.float64)
        n = R_gt.shape[0]
        if n != num_frames:
            raise ValueError(f"item {i} has {n} frames, expected {num_frames}")
        cat = str(item.get("category", "all"))
        g = torch.Generator().manual_seed(sample_seed(seed, num_frames, i))
        pred = predictor.predict(item, num_hypotheses, g)
        if pred.num_hypotheses != num_hypotheses or pred.R_cam_from_world.shape[1] != n:
            raise ValueError(f"{predictor.name}: prediction has shape "
                             f"{tuple(pred.R_cam_from_world.shape[:2])}, expected "
                             f"({num_hypotheses}, {n})")
        chosen = {"first": 0}
        if "best_of_k_oracle" in selections:
            chosen["best_of_k_oracle"] = select_best_hypothesis(pred, R_gt, t_gt)
        for sel, k in chosen.items():
            for p in protos:
                rec = evaluate_sample(p, (pred.R_cam_from_world[k], pred.t_cam_from_world[k]),
                                      (R_gt, t_gt), valid=pred.valid[k], category=cat)
                records[sel][p].append(rec)
        pd_first = metrics.pairwise_errors(pred.R_cam_from_world[0], pred.t_cam_from_world[0],
                                           R_gt, t_gt, valid=pred.valid[0])
        samples.append({"index": int(i), "category": cat, "sequence": str(item.get("sequence")),
                        "best_index": int(chosen.get("best_of_k_oracle", 0)),
                        "mean_rot_err_deg_first": float(pd_first[0].mean()),
                        "mean_trans_err_deg_first": float(pd_first[1].mean()),
                        "rra15_first": metrics.accuracy(pd_first[0], 15),
                        "rta15_first": metrics.accuracy(pd_first[1], 15)})
        for part in times:
            v = pred.extra.get(f"time_{part}_s")
            if v is not None:
                times[part].append(float(v))
    tables = {s: {p: aggregate(p, records[s][p]) for p in protos} for s in selections}
    timing = {"num_samples": len(idx)}
    for part, vals in times.items():
        timing[f"{part}_s_mean"] = float(np.mean(vals)) if vals else None
        timing[f"{part}_s_median"] = float(np.median(vals)) if vals else None
    return {"tables": tables, "samples": samples, "timing": timing}


# ------------------------------------------------------------------ harness
DatasetArg = str | DatasetSpec | Callable[[int], Any] | Any


def _dataset_for(dataset_spec: DatasetArg, n: int, image_size: int | None, load_images: bool,
                 seed: int, options: dict[str, Any], split: str = "test") -> Any:
    if isinstance(dataset_spec, str | DatasetSpec):
        return build_dataset(dataset_spec, split, n, image_size=image_size or 224,
                             load_images=load_images, seed=seed, **options)
    if callable(dataset_spec) and not hasattr(dataset_spec, "__getitem__"):
        return dataset_spec(n)
    return dataset_spec  # an in-memory dataset (a list of items or a Dataset)


def run_eval(
    method: str | Predictor | Sequence[str | Predictor],
    dataset_spec: DatasetArg,
    num_frames: int | str | Sequence[int] = 10,
    num_hypotheses: int = 1,
    seed: int = 0,
    steps: int = 30,
    solver: str = DEFAULT_SOLVER,
    protocols: Sequence[str] = ("posediffusion", "relpose"),
    out_dir: str | Path | None = None,
    device: str = "cpu",
    max_sequences: int | None = None,
    dataset_options: dict[str, Any] | None = None,
    prior_scale: float = 1.0,
    split: str = "test",
) -> dict[str, Any]:
    """Evaluate one or several methods on a test set, for one or several frame counts.

    Args:
        method: method spec(s) (``"quacamfm:RUN_DIR"``, ``"oracle"``, ``"random"``,
            ``"label=name:arg"``) or :class:`Predictor` instances.
        dataset_spec: a spec string (module docstring), a callable ``N -> dataset``, or an
            in-memory dataset (indexable items of the shared interface) of one N.
        num_frames: ``N``, a list of N or ``"3:20"`` (the paper sweeps 3..20).
        num_hypotheses: ``K`` samples per item (first and oracle best-of-K are reported).
        seed: protocol sampling seed and base of the per-item generator seeds.
        steps, solver: integration settings passed to the flow-matching predictors.
        protocols: ``"posediffusion"`` and/or ``"relpose"``.
        out_dir: if given, write metrics.json, metrics.csv, tables and plots there
            (:func:`quacamfm.evaluation.report.write_report`).
        device: torch device of the predictors.
        max_sequences: at most this many items per category (quick runs).
        dataset_options: extra keyword arguments of the dataset class (``min_frames``, ...).
        prior_scale: scale of the flow models' prior draws in [0, 1] (1: the paper's
            sampling; other methods ignore it, see :meth:`quacamfm.flow.PosePrior.sample`).
        split: ``"test"`` (the default), or ``"val"`` to choose settings on a CO3D-format
            dataset's validation split without touching its test split.

    Returns:
        ``{"format", "config", "methods": {label: config}, "results": [rows], "timing": [rows],
        "samples": [rows]}``; each result row is ``{"method", "num_frames", "selection",
        "protocol", "num_samples", "mean": {metric: %}, "per_category": {cat: {...}}}``.
    """
    if int(num_hypotheses) != num_hypotheses or num_hypotheses < 1:
        raise ValueError(f"num_hypotheses must be a positive integer, got {num_hypotheses!r}")
    frames = parse_frames(num_frames)
    protos = [get_protocol(p).value for p in protocols]
    if not protos:
        raise ValueError("no protocols given")
    specs = [method] if isinstance(method, str | Predictor) else list(method)
    if not specs:
        raise ValueError("no methods given")
    if split not in ("test", "val"):
        raise ValueError(f"split must be 'test' or 'val', got {split!r}")
    prior_scale = check_prior_scale(prior_scale)
    predictors = [build_predictor(s, device=device, steps=steps, solver=solver,
                                  prior_scale=prior_scale) for s in specs]
    labels = [p.name for p in predictors]
    if len(set(labels)) != len(labels):
        raise ValueError(f"method labels must be unique, got {labels}; name them with "
                         "LABEL=METHOD[:ARG]")
    options = dict(dataset_options or {})
    results: dict[str, Any] = {
        "format": "quacamfm-eval/1",
        "config": {"dataset": str(dataset_spec) if isinstance(dataset_spec, str | DatasetSpec)
                   else type(dataset_spec).__name__, "frames": frames,
                   "num_hypotheses": int(num_hypotheses), "seed": int(seed), "steps": int(steps),
                   "solver": solver, "prior_scale": prior_scale, "split": split,
                   "protocols": protos, "device": str(device), "max_sequences": max_sequences,
                   "dataset_options": {k: str(v) for k, v in options.items()}},
        "methods": {p.name: p.config for p in predictors},
        "results": [], "timing": [], "samples": [],
    }
    for n in frames:
        cache: dict[tuple[int | None, bool], Any] = {}
        for pred in predictors:
            key = (pred.image_size, bool(pred.needs_images))
            if key not in cache:
                cache[key] = _dataset_for(dataset_spec, n, pred.image_size, pred.needs_images,
                                          seed, options, split)
            ds = cache[key]
            idx = items_per_category(ds, max_sequences)
            if not idx:
                raise ValueError(_no_items(dataset_spec, n, ds, split))
            log.info("eval %s N=%d on %d items", pred.name, n, len(idx))
            out = evaluate_predictor(pred, ds, n, int(num_hypotheses), seed, protos, idx)
            for sel, by_proto in out["tables"].items():
                for proto, table in by_proto.items():
                    nsamp = sum(int(c.get("num_samples", 0))
                                for c in table["per_category"].values())
                    results["results"].append({
                        "method": pred.name, "num_frames": n, "selection": sel,
                        "protocol": proto, "num_samples": nsamp,
                        "num_hypotheses": int(num_hypotheses),
                        "mean": _clean(table["mean"]), "per_category": _clean(
                            table["per_category"])})
            results["timing"].append({"method": pred.name, "num_frames": n} | out["timing"])
            results["samples"].extend({"method": pred.name, "num_frames": n} | s
                                      for s in out["samples"])
    if out_dir is not None:
        results["files"] = write_report(results, out_dir)
    return results


def _no_items(spec: Any, n: int, ds: Any, split: str = "test") -> str:
    """Why a test (or validation) set has no item of ``n`` frames (from the dataset's reading
    statistics)."""
    msg = f"no {split} items of --frames {n} in {spec}"
    st = getattr(ds, "stats", None)
    if not isinstance(st, dict) or not st.get("sequences_read"):
        return msg + f" (the {split} split is empty)"
    longest = st.get("longest_sequence")
    few = st.get("dropped_few_frames", 0)
    why = (f": {st['sequences_read']} {split} sequences read, the longest has {longest} frames"
           if longest is not None else f": {st['sequences_read']} {split} sequences read")
    if few:
        why += (f"; {few} have fewer than the {getattr(ds, 'min_frames', n)} frames required "
                "(ask for fewer --frames, or lower --min-frames)")
    other = {k: v for k, v in st.items()
             if k.startswith("dropped_") and v and k != "dropped_few_frames"}
    if other:
        why += f"; dropped by the other filters: {other}"
    return msg + why


def _clean(obj: Any) -> Any:
    """Plain floats / ints for JSON (NaN and inf become None)."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, torch.Tensor):
        return _clean(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
