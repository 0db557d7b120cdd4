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

Dataset specs (``KIND:ROOT[:CATEGORIES]``):

* ``synthetic:ROOT[:seen|unseen|all]`` -- the generated CO3D-format dataset; categories from
  ``ROOT/synth_meta.json``; the CO3D "at least 50 frames" filter is relaxed to ``N``;
* ``co3d:ROOT[:seen|unseen|all|cat1,cat2]`` -- CO3Dv2 test split (official or preprocessed);
* ``re10k:ROOT`` -- RealEstate10K test split (zero-shot);
* ``photos:FOLDER`` -- a folder of photos with ground-truth cameras
  (:class:`quacamfm.data.photos.PhotoFolder`).
"""

from __future__ import annotations

import inspect
import json
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from . import metrics
from .predictors import Prediction, Predictor, build_predictor
from .protocols import aggregate, evaluate_sample, get_protocol

__all__ = [
    "DatasetSpec",
    "parse_dataset_spec",
    "build_dataset",
    "parse_frames",
    "sample_seed",
    "select_best_hypothesis",
    "evaluate_predictor",
    "run_eval",
    "SELECTIONS",
]

log = logging.getLogger(__name__)

DATASET_KINDS = ("synthetic", "co3d", "re10k", "photos")
#: selection keys in the results, in table order
SELECTIONS = ("first", "best_of_k_oracle")
_CATEGORY_SETS = ("seen", "unseen", "all")


# ------------------------------------------------------------------ dataset specs
@dataclass(frozen=True)
class DatasetSpec:
    """A parsed dataset spec (see the module docstring)."""

    kind: str
    root: Path
    categories: str | None = None

    def __str__(self) -> str:
        tail = f":{self.categories}" if self.categories else ""
        return f"{self.kind}:{self.root}{tail}"


def parse_dataset_spec(spec: str) -> DatasetSpec:
    """``"co3d:/data/co3d:unseen"`` -> :class:`DatasetSpec`; errors name the spec or path."""
    s = str(spec).strip()
    kind, sep, rest = s.partition(":")
    kind = kind.strip().lower()
    if not sep or not rest:
        raise ValueError(f"dataset spec {spec!r} must look like KIND:PATH with KIND one of "
                         f"{list(DATASET_KINDS)} (e.g. co3d:/data/co3d:seen)")
    if kind not in DATASET_KINDS:
        raise ValueError(f"unknown dataset kind {kind!r} in {spec!r}; expected one of "
                         f"{list(DATASET_KINDS)}")
    root, cats = Path(rest), None
    if not root.exists() and ":" in rest and kind in ("synthetic", "co3d"):
        head, _, tail = rest.rpartition(":")
        root, cats = Path(head), tail.strip()
        if not cats:
            raise ValueError(f"empty category selection in dataset spec {spec!r}")
        if kind == "synthetic" and cats.lower() not in _CATEGORY_SETS:
            raise ValueError(f"synthetic category selection must be one of {_CATEGORY_SETS}, "
                             f"got {cats!r} in {spec!r}")
    if not root.exists():
        raise FileNotFoundError(f"dataset path not found: {root} (from spec {spec!r})")
    return DatasetSpec(kind, root, cats)


def _synthetic_categories(root: Path, which: str | None) -> list[str]:
    meta_path = root / "synth_meta.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"synthetic dataset metadata not found: {meta_path}")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"cannot parse {meta_path}: {exc}") from exc

    def get(key: str) -> list[str]:
        for k in (key, f"{key}_categories"):
            if k in meta:
                return [str(c) for c in meta[k]]
        cats = meta.get("categories")
        if isinstance(cats, dict) and key in cats:
            return [str(c) for c in cats[key]]
        raise ValueError(f"{meta_path} lists no '{key}' categories (keys: {sorted(meta)})")

    which = (which or "seen").lower()
    if which == "all":
        return sorted(set(get("seen")) | set(get("unseen")))
    return get(which)


def _call_supported(cls: Callable, **kwargs: Any) -> Any:
    """Call ``cls`` with the keyword arguments its signature accepts (others dropped)."""
    params = inspect.signature(cls).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return cls(**kwargs)
    return cls(**{k: v for k, v in kwargs.items() if k in params})


def build_dataset(
    spec: str | DatasetSpec,
    num_frames: int,
    image_size: int = 224,
    load_images: bool = True,
    seed: int = 0,
    **options: Any,
) -> torch.utils.data.Dataset:
    """Test-split dataset of a spec with ``num_frames`` frames per item (protocol sampling).

    ``options`` go to the dataset class (e.g. ``min_frames``, ``subset``, ``layout``).
    """
    ds = spec if isinstance(spec, DatasetSpec) else parse_dataset_spec(spec)
    common = {"num_frames": int(num_frames), "image_size": int(image_size),
              "load_images": bool(load_images), "seed": int(seed)}
    if ds.kind in ("co3d", "synthetic"):
        from quacamfm.data.co3d import Co3dDataset

        if ds.kind == "synthetic":
            cats: Any = _synthetic_categories(ds.root, ds.categories)
            options.setdefault("min_frames", int(num_frames))
        else:
            cats = ds.categories
        return Co3dDataset(ds.root, categories=cats, split="test", **common, **options)
    if ds.kind == "re10k":
        from quacamfm.data.re10k import Re10kDataset

        return Re10kDataset(ds.root, split=options.pop("split", "test"), **common, **options)
    try:
        from quacamfm.data.photos import PhotoFolder
    except ImportError as exc:
        raise RuntimeError(f"photos datasets need quacamfm.data.photos ({exc})") from exc
    folder = _call_supported(PhotoFolder, path=ds.root, image_size=int(image_size), **options)
    return PhotoSubset(folder, int(num_frames), int(seed))


class PhotoSubset(torch.utils.data.Dataset):
    """One item of ``N`` photos of a :class:`~quacamfm.data.photos.PhotoFolder` with ground
    truth: ``N`` frames drawn without replacement with ``numpy.random.default_rng(seed)``,
    sorted by file name (reference = first), re-canonicalised on the subset."""

    def __init__(self, folder: Any, num_frames: int, seed: int = 0) -> None:
        if not getattr(folder, "has_ground_truth", False):
            raise ValueError(f"photo folder {getattr(folder, 'folder', '?')} has no ground-truth "
                             "cameras (gt_cameras.npz, transforms.json or a COLMAP model)")
        self.folder = folder
        self.full = folder[0]
        total = int(self.full["R_cam_from_world"].shape[0])
        if num_frames > total:
            raise ValueError(f"photo folder {getattr(folder, 'folder', '?')} has {total} photos, "
                             f"fewer than N={num_frames}")
        pick = np.random.default_rng(seed).choice(total, size=num_frames, replace=False)
        self.index = sorted(int(k) for k in pick)
        self.test_tuples = [("photos", str(self.full.get("sequence")), self.index)]

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i: int) -> dict[str, Any]:
        if i != 0:
            raise IndexError(f"index {i} out of range for 1 item")
        from quacamfm.geometry.canonical import canonicalize

        full, idx, total = self.full, self.index, int(self.full["R_cam_from_world"].shape[0])
        item: dict[str, Any] = {}
        for k, v in full.items():
            if isinstance(v, torch.Tensor) and v.ndim >= 1 and v.shape[0] == total:
                item[k] = v[idx]
            elif isinstance(v, list) and len(v) == total:
                item[k] = [v[j] for j in idx]
            else:
                item[k] = v
        # the folder's canonical frame is that of its first photo: redo it for the subset
        R, t, scale = canonicalize(item["R_cam_from_world"].double(),
                                   item["t_cam_from_world"].double(), ref=0)
        item["R_cam_from_world"], item["t_cam_from_world"] = R.float(), t.float()
        item["scale"] = (scale * torch.as_tensor(full.get("scale", 1.0))).float().reshape(())
        return item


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


def _items(dataset: Any, max_sequences: int | None) -> list[int]:
    """Item indices, at most ``max_sequences`` per category (categories from the dataset's
    ``test_tuples`` when it has them), in dataset order."""
    n = len(dataset)
    if max_sequences is None:
        return list(range(n))
    if max_sequences < 1:
        raise ValueError(f"max_sequences must be >= 1, got {max_sequences}")
    tuples = getattr(dataset, "test_tuples", None)
    cats = [t[0] if len(t) == 3 else "all" for t in tuples] if tuples else None
    if cats is None or len(cats) != n:
        return list(range(min(n, max_sequences)))
    seen: dict[str, int] = {}
    keep = []
    for i, c in enumerate(cats):
        if seen.get(c, 0) < max_sequences:
            seen[c] = seen.get(c, 0) + 1
            keep.append(i)
    return keep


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
                        "mean_trans_err_deg_first": float(pd_first[1].mean())})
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
                 seed: int, options: dict[str, Any]) -> Any:
    if isinstance(dataset_spec, str | DatasetSpec):
        return build_dataset(dataset_spec, n, image_size=image_size or 224,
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
    solver: str = "euler",
    protocols: Sequence[str] = ("posediffusion", "relpose"),
    out_dir: str | Path | None = None,
    device: str = "cpu",
    max_sequences: int | None = None,
    dataset_options: dict[str, Any] | None = None,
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
    predictors = [build_predictor(s, device=device, steps=steps, solver=solver) for s in specs]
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
                   "solver": solver, "protocols": protos, "device": str(device),
                   "max_sequences": max_sequences,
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
                                          seed, options)
            ds = cache[key]
            idx = _items(ds, max_sequences)
            if not idx:
                raise ValueError(_no_items(dataset_spec, n, ds))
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
        from .report import write_report

        results["files"] = write_report(results, out_dir)
    return results


def _no_items(spec: Any, n: int, ds: Any) -> str:
    """Why a test set has no item of ``n`` frames (from the dataset's reading statistics)."""
    msg = f"no test items of --frames {n} in {spec}"
    st = getattr(ds, "stats", None)
    if not isinstance(st, dict) or not st.get("sequences_read"):
        return msg + " (the test split is empty)"
    longest = st.get("longest_sequence")
    few = st.get("dropped_few_frames", 0)
    why = (f": {st['sequences_read']} test sequences read, the longest has {longest} frames"
           if longest is not None else f": {st['sequences_read']} test sequences read")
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
