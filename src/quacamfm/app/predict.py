"""Predict the cameras of a folder of photos and write every export (``quacamfm predict``).

:func:`predict_folder` reads a folder of photos with :class:`~quacamfm.data.photos.PhotoFolder`,
builds each method from the catalog (:func:`quacamfm.methods.build_predictor`, the same
``[LABEL=]NAME[:ARG]`` specs as ``eval``; a checkpoint method given without ``:CHECKPOINT`` uses
``--checkpoint`` or the embedded model), runs it with K hypotheses (recording the flow when the
method declares it can, ``Predictor.can_record``), and writes the exports of
:mod:`quacamfm.app.exports` **safely**: into a staging folder published into ``OUT`` only once
complete (:func:`quacamfm.outputs.staged_output`); a file in ``OUT`` is replaced only if an
earlier export wrote it, and an ``OUT`` that is, contains or lies inside an input (the photos,
their ground truth, a checkpoint) is refused.

With K > 1 each method runs as ``consensus:<method>`` (every hypothesis aligned onto the medoid
and averaged) or ``medoid:<method>`` (``aggregate``); ``uncertainty_deg`` is each camera's spread
around the medoid. Poses are ``cam_from_world`` in OpenCV axes, quaternions XYZW, re-expressed so
that the first posed camera is the identity (the translation scale is the method's, arbitrary).
Cameras a method could not pose (COLMAP's unregistered images) are left out of the export and
named in ``prediction.json``. Intrinsics are **not predicted** by the learned methods: the
exported focal length / principal point are those the model was given (the ground truth's when
present, else ``focal_guess * max(H, W)`` with the centre as principal point), mapped back to the
original photo size.
"""

from __future__ import annotations

import importlib.util
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import roma
import torch
from tqdm.auto import tqdm

from quacamfm.data.photos import PhotoFolder
from quacamfm.evaluation.score import format_table, score_named
from quacamfm.flow import check_prior_scale
from quacamfm.flow.solvers import DEFAULT_SOLVER, SOLVERS
from quacamfm.geometry.cameras import Cameras, crop_to_original_intrinsics
from quacamfm.geometry.canonical import to_reference_frame
from quacamfm.inference.predictor import Prediction, Predictor
from quacamfm.io import NamedCameras
from quacamfm.methods import (
    CATALOG,
    build_predictor,
    checkpoint_method,
    parse_method_spec,
    spec_checkpoints,
)
from quacamfm.outputs import check_output_dir, list_files, staged_output
from quacamfm.utils import read_json

from . import exports
from .assets import default_checkpoint

__all__ = [
    "AGGREGATES",
    "SOLVERS",
    "MethodRun",
    "PredictResult",
    "predict_folder",
    "format_score",
    "owned_files",
    "method_specs",
    "default_method",
]


#: how the exported cameras are chosen from K > 1 hypotheses (a wrapper of the catalog)
AGGREGATES = ("consensus", "medoid")
_EXPORT_MARKERS = ("cameras.json", "prediction.json")
#: files every export writes (checked against foreign files before any work)
_EXPORT_FILES = ("cameras.json", "colmap/cameras.txt", "colmap/images.txt",
                 "colmap/points3D.txt", "transforms.json", "viewer.html", "prediction.json")


@dataclass
class MethodRun:
    """One method's result on the folder. Rotations cam_from_world, OpenCV axes, float64.

    Attributes:
        label: table / viewer label; spec: the method spec run; checkpoint: its file (or None).
        prediction: the predictor's output (K hypotheses, the aggregate first when K > 1).
        posed: ``(N,)`` bool, cameras the method gave a pose.
        R_export: ``(M, 3, 3)``, t_export: ``(M, 3)`` the exported cameras (the posed ones,
            the first of them the identity).
        spread_deg: ``(N,)`` per-camera spread around the medoid (K > 1) or None.
        R_traj: ``(T, N, 3, 3)``, t_traj: ``(T, N, 3)`` the recorded path of the exported
            hypothesis, its last state the exported cameras (T = 1 when not recorded).
        selection: ``"consensus"``, ``"medoid"`` or ``"single"``; time_s: wall time of the method.
    """

    label: str
    spec: str
    checkpoint: str | None
    prediction: Prediction
    posed: torch.Tensor
    R_export: torch.Tensor
    t_export: torch.Tensor
    spread_deg: torch.Tensor | None
    R_traj: torch.Tensor
    t_traj: torch.Tensor
    selection: str
    time_s: float
    config: dict = field(default_factory=dict)


@dataclass
class PredictResult:
    """What :func:`predict_folder` wrote and computed."""

    out: Path
    names: list[str]
    cameras: NamedCameras  # the first method's exported cameras
    runs: list[MethodRun]
    score: dict | None
    files: list[str]
    time_s: float


def owned_files(out: Path) -> list[str] | None:
    """Relative paths of the files an earlier export in ``out`` wrote (its ``prediction.json``
    manifest); ``None`` when ``out`` holds no earlier export."""
    if not all((out / m).is_file() for m in _EXPORT_MARKERS):
        return None
    try:
        facts = read_json(out / "prediction.json")
    except ValueError:
        return None
    if not isinstance(facts, dict):
        return None
    if isinstance(facts.get("written"), list):
        return [str(f) for f in facts["written"]]
    files = [str(f) for f in facts.get("files", [])]  # exports written before "written"
    return ([f for f in files if not f.endswith("/")]
            + [f"{d}{n}" for d in files if d.endswith("/")
               for n in ("cameras.txt", "images.txt", "points3D.txt")])


def method_specs(methods: list[str] | None, checkpoint: str | Path | None, hypotheses: int,
                 aggregate: str, prefer_sfm: bool = False) -> tuple[list[str], Path]:
    """The catalog specs to run and the default checkpoint. No ``methods``: the method the
    checkpoint holds. With K > 1 a spec that is not already a wrapper gets ``aggregate:``."""
    ck = Path(checkpoint) if checkpoint is not None else default_checkpoint()
    if not ck.exists():
        raise FileNotFoundError(f"--checkpoint not found: {ck}")
    if methods:
        specs = list(methods)
    else:
        specs = [default_method(ck) if prefer_sfm else checkpoint_method(ck)]
    parsed = [parse_method_spec(s) for s in specs]
    names = [name for _, name, _ in parsed]
    out = []
    for s, (label, name, arg) in zip(specs, parsed):
        if "=" not in str(s).split(":", 1)[0] and names.count(name) == 1:
            label = name  # the viewer's and the tables' label: the method, not its file
        if hypotheses > 1 and not _aggregated(name, arg):
            name = f"{aggregate}:{name}"
        out.append(f"{label}={name}" + (f":{arg}" if arg else ""))
    return out, ck


def _aggregated(name: str, arg: str | None) -> bool:
    """Whether a spec's K answers need no ``consensus:`` / ``medoid:`` added: it aggregates
    them already (through any ``mirrored:``), or they are K copies of one answer."""
    spec = CATALOG[name]
    while spec.wraps and not spec.aggregates and arg:
        _, name, arg = parse_method_spec(arg)
        spec = CATALOG[name]
    return spec.aggregates or spec.deterministic


def default_method(checkpoint: str | Path | None = None) -> str:
    """What ``quacamfm predict`` runs without ``--method``: ``quacamfm-sfm`` (the flow fused
    with geometry: every camera posed) when the checkpoint (default: the embedded one) holds a
    QuacamFM model and the method's extras are installed; else the method it holds."""
    held = checkpoint_method(Path(checkpoint) if checkpoint is not None else default_checkpoint())
    sfm = CATALOG["quacamfm-sfm"]
    if held == sfm.checkpoint_of and all(importlib.util.find_spec(m) for m, _ in sfm.extras):
        return sfm.name
    return held


def _checkpoints(pred: Predictor) -> list[str]:
    """The checkpoints a predictor runs, through wrappers (``inner``) and ensembles
    (``members``)."""
    out = [str(pred.config["checkpoint"])] if pred.config.get("checkpoint") else []
    for p in [getattr(pred, "inner", None), *getattr(pred, "members", ())]:
        if p is not None:
            out += [c for c in _checkpoints(p) if c not in out]
    return out


def _run(pred: Predictor, spec: str, item: dict[str, Any], k: int, seed: int, device: str,
         selection: str) -> MethodRun:
    gen = torch.Generator().manual_seed(int(seed))  # CPU: draws move to the method's device
    t0 = time.perf_counter()
    p = pred.predict(item, k, gen, record=pred.can_record)
    elapsed = time.perf_counter() - t0
    R = p.R_cam_from_world[0].to(torch.float64)
    t = p.t_cam_from_world[0].to(torch.float64)
    posed = p.valid[0] & torch.isfinite(R).flatten(1).all(-1) & torch.isfinite(t).all(-1)
    if not posed.any():
        raise RuntimeError(f"method {pred.name!r} gave no camera a pose (e.g. COLMAP could not "
                           "reconstruct these photos)")
    ref = int(torch.nonzero(posed)[0])
    eye = torch.eye(3, dtype=torch.float64)
    R = roma.special_procrustes(torch.where(posed[:, None, None], R, eye))  # exact rotations
    R_all, t_all = to_reference_frame(R, torch.where(posed[:, None], t, 0.0), ref=ref)
    R_all = roma.special_procrustes(R_all)
    spread = p.extra.get("spread_deg")
    spread = None if spread is None or k == 1 else torch.as_tensor(spread, dtype=torch.float64)
    if p.R_traj is not None:
        R_traj = roma.special_procrustes(p.R_traj[:, 0].to(torch.float64))
        t_traj = p.t_traj[:, 0].to(torch.float64).clone()
        R_traj[-1], t_traj[-1] = R_all, t_all
    else:
        R_traj, t_traj = R_all[None], t_all[None]
    ckpts = _checkpoints(pred)
    return MethodRun(pred.name, spec, ckpts[0] if ckpts else None, p, posed, R_all[posed],
                     t_all[posed], spread, R_traj, t_traj, selection, elapsed, dict(pred.config))


def _folder_label(folder: Path) -> str:
    return f"{folder.parent.name}/{folder.name}" if folder.name == "images" else folder.name


def _check_options(hypotheses, steps, solver, aggregate, device) -> None:
    if isinstance(hypotheses, bool) or int(hypotheses) != hypotheses or hypotheses < 1:
        raise ValueError(f"--hypotheses must be a positive integer, got {hypotheses!r}")
    if isinstance(steps, bool) or int(steps) != steps or steps < 1:
        raise ValueError(f"--steps must be a positive integer, got {steps!r}")
    if solver not in SOLVERS:
        raise ValueError(f"--solver must be one of {SOLVERS}, got {solver!r}")
    if aggregate not in AGGREGATES:
        raise ValueError(f"--aggregate must be one of {AGGREGATES}, got {aggregate!r}")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: CUDA is not available on this machine")
    if str(device) != "cpu" and not str(device).startswith("cuda"):
        raise ValueError(f"--device must be 'cpu' or 'cuda[:i]', got {device!r}")


def predict_folder(
    photos: str | Path,
    out: str | Path,
    checkpoint: str | Path | None = None,
    methods: list[str] | None = None,
    hypotheses: int = 1,
    steps: int = 30,
    solver: str = DEFAULT_SOLVER,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
    overwrite: bool = False,
    aggregate: str = "consensus",
    max_side: int = 1024,
    focal_guess: float = 1.2,
    thumb_px: int = 96,
    write_figures: bool = True,
    prefer_sfm: bool = False,
    prior_scale: float = 1.0,
) -> PredictResult:
    """Predict the cameras of the photos in ``photos`` and write the exports under ``out``.

    Args:
        photos: folder of photos (see :class:`~quacamfm.data.photos.PhotoFolder`).
        out: export folder: absent, empty or an earlier export (``overwrite``: any folder;
            its files that no earlier export wrote are kept and never replaced). Refused when
            it is, contains or lies inside the photo folder, its ground truth or a checkpoint.
        checkpoint: run directory or checkpoint file used by checkpoint methods given without
            one; default the embedded model.
        methods: catalog specs ``[LABEL=]NAME[:ARG]`` (``quacamfm methods``); default the
            method the checkpoint holds (the command line's default is :func:`default_method`:
            ``quacamfm-sfm`` when its extras are installed, ``prefer_sfm=True``). The first is
            exported; all are shown in the viewer and scored.
        hypotheses: K samples per method (K > 1: per-camera uncertainty, and the exported
            cameras chosen by ``aggregate``: ``"consensus"`` or ``"medoid"``).
        steps, solver, seed, device: flow integration and randomness.
        prior_scale: scale of the flow models' prior draws in [0, 1] (1, the paper's sampling,
            by default; :meth:`quacamfm.flow.PosePrior.sample`); the other methods ignore it.
        progress: tqdm bar on stderr.
    Raises:
        FileNotFoundError / ValueError naming the folder, photo, checkpoint or value at fault;
        nothing is written then.
    """
    t_start = time.perf_counter()
    photos, out = Path(photos), Path(out)
    _check_options(hypotheses, steps, solver, aggregate, device)
    try:
        prior_scale = check_prior_scale(prior_scale)
    except ValueError as e:
        raise ValueError(f"--prior-scale: {e}") from None
    k = int(hypotheses)
    probe = PhotoFolder(photos, image_size=1, max_side=max_side, focal_guess=focal_guess)
    ck = Path(checkpoint) if checkpoint is not None else default_checkpoint()
    inputs = [probe.folder, probe.gt_source, photos, ck]
    inputs += [c for s in methods or [] for c in spec_checkpoints(s, ck)]
    owned = owned_files(out) if out.is_dir() else None
    check_output_dir(out, inputs=inputs, owned=owned, names=_EXPORT_FILES, overwrite=overwrite,
                     what="`quacamfm predict` export")  # before any work
    specs, default_ck = method_specs(methods, ck, k, aggregate, prefer_sfm)
    labels = [parse_method_spec(s)[0] for s in specs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"each --method needs its own label, got {labels}; name them, e.g. "
                         "--method A=quacamfm:runA --method B=quacamfm:runB")

    bar = tqdm(total=len(specs) * 2 + 2, desc="predict", unit="stage", disable=not progress)
    preds = []
    for s in specs:
        bar.set_postfix_str(f"load {parse_method_spec(s)[0]}")
        preds.append(build_predictor(s, default_checkpoint=default_ck, device=device,
                                     steps=int(steps), solver=solver, prior_scale=prior_scale))
        bar.update(1)
    # only where a flow model itself samples several of the K (quacamfm-sfm's K are copies)
    coincide = [p.name for p in preds if p.coinciding_draws(k)]
    if coincide:
        warnings.warn(f"--prior-scale 0 with {k} hypotheses: every flow hypothesis starts at the "
                      f"identity, so one flow model's hypotheses coincide ({', '.join(coincide)}); "
                      "their spread (uncertainty_deg) then measures no uncertainty and their "
                      "consensus is one draw. Use -K 1 at scale 0, or a scale above 0 for K > 1",
                      stacklevel=2)

    bar.set_postfix_str("photos")
    items = _Items(photos, [p.image_size for p in preds if p.image_size is not None], max_side,
                   focal_guess)
    bar.update(1)
    selection = aggregate if k > 1 else "single"
    runs: list[MethodRun] = []
    for s, pred in zip(specs, preds):
        bar.set_postfix_str(f"run {pred.name}")
        runs.append(_run(pred, s, items.item_for(pred), k, seed, device, selection))
        bar.update(1)

    photos_ = items.photos()
    main = runs[0]
    named = photos_.named(main, with_spread=True)
    score = _score(runs, photos_, items.folder, k)
    view = _viewer_runs(runs)
    bar.set_postfix_str("export")
    label = _folder_label(items.folder.folder)
    notes = _notes(runs, named, photos_, label, k, steps, solver, score, prior_scale)
    facts = _prediction_facts(main, named.names, k, items.first, focal_guess,
                              coincide=preds[0].coinciding_draws(k))
    paths = [p for p, ok in zip(photos_.paths, main.posed.tolist()) if ok]
    with staged_output(out, owned or ()) as tmp:
        files = [exports.write_cameras_json(tmp, named, facts)]
        colmap = exports.write_colmap(tmp, named)
        files += ([colmap] if colmap else []) + [
            exports.write_transforms(tmp, named, items.folder.folder, out),
            exports.write_viewer_page(tmp, named, view, paths, photos_.gt, named.uncertainty_deg,
                                      f"QuacamFM: {label}", notes, thumb_px)]
        if write_figures:
            files += exports.write_figures(tmp, named, view, photos_.gt, label)
        if score is not None:
            files.append(exports.write_json(tmp, "score.json", score))
        files.append("prediction.json")
        exports.write_json(tmp, "prediction.json", {
            "photos": str(items.folder.folder), "num_photos": len(photos_.names),
            "names": named.names,
            "not_posed": [nm for nm, ok in zip(photos_.names, main.posed.tolist()) if not ok],
            "hypotheses": k, "aggregate": aggregate, "steps": int(steps), "solver": solver,
            "prior_scale": prior_scale,
            "seed": int(seed), "device": str(device),
            "focal_guessed": bool(items.first["focal_guessed"]),
            "methods": [{"label": r.label, "spec": r.spec, "checkpoint": r.checkpoint,
                         "selection": r.selection, "time_s": r.time_s, "config": r.config,
                         "num_posed": int(r.posed.sum()), "facts": _facts(r.prediction)}
                        for r in runs],
            "time_total_s": time.perf_counter() - t_start, "files": files,
            "written": sorted([*list_files(tmp), "prediction.json"]),
        })
    bar.update(1)
    bar.close()
    return PredictResult(out, named.names, named, runs, score, files,
                         time.perf_counter() - t_start)


class _Items:
    """The folder read once per crop size the methods need (a method without one, e.g. COLMAP,
    takes the first size: it reads the photos' files)."""

    def __init__(self, photos: Path, sizes: list[int], max_side: int, focal_guess: float):
        self.sizes = sizes or [224]
        self.folders: dict[int, PhotoFolder] = {}
        self.items: dict[int, dict] = {}
        for size in self.sizes:
            if size not in self.items:
                self.folders[size] = PhotoFolder(photos, image_size=size,
                                                 max_side=max(max_side, size),
                                                 focal_guess=focal_guess, allow_partial_gt=True)
                self.items[size] = self.folders[size][0]
        self.first, self.folder = self.items[self.sizes[0]], self.folders[self.sizes[0]]

    def item_for(self, pred: Predictor) -> dict[str, Any]:
        return self.items[pred.image_size if pred.image_size is not None else self.sizes[0]]

    def photos(self) -> _Photos:
        return _Photos(self.first, self.folder)


class _Photos:
    """Names, files, original-size intrinsics and ground truth of the photos (all N)."""

    def __init__(self, item: dict[str, Any], folder: PhotoFolder) -> None:
        self.paths = [Path(p) for p in item["paths"]]
        self.names = [p.name for p in self.paths]
        self.hw = item["original_hw"].to(torch.float64)
        self.focal, self.principal = crop_to_original_intrinsics(
            item["focal_px"], item["principal_px"], int(item["images"].shape[-1]), self.hw)
        self.gt = folder.partial_ground_truth  # ground truth of some photos only: scores those
        if "R_cam_from_world" in item:
            self.gt = NamedCameras(self.names, Cameras(
                torch.as_tensor(item["R_cam_from_world"], dtype=torch.float64),
                torch.as_tensor(item["t_cam_from_world"], dtype=torch.float64), self.focal,
                self.principal, self.hw))

    def named(self, run: MethodRun, with_spread: bool = False) -> NamedCameras:
        """The cameras ``run`` posed: the intrinsics the method estimated
        (``extra["focal_px"]`` / ``["principal_px"]``, full-resolution pixels) or else the
        photos'; the method's per-camera facts (``extra["cameras_info"]``)."""
        m = run.posed
        extra = run.prediction.extra
        focal, principal = self.focal, self.principal
        if extra.get("focal_px") is not None and extra.get("principal_px") is not None:
            focal = torch.as_tensor(extra["focal_px"], dtype=torch.float64)
            principal = torch.as_tensor(extra["principal_px"], dtype=torch.float64)
        cams = Cameras(run.R_export, run.t_export, focal[m], principal[m], self.hw[m])
        unc = run.spread_deg[m] if with_spread and run.spread_deg is not None else None
        info = extra.get("cameras_info")
        info = None if info is None else [d for d, ok in zip(info, m.tolist()) if ok]
        return NamedCameras([nm for nm, ok in zip(self.names, m.tolist()) if ok], cams,
                            uncertainty_deg=unc, info=info)


def _score(runs: list[MethodRun], photos: _Photos, folder: PhotoFolder, k: int) -> dict | None:
    """``score.json``: every method against the ground truth (both protocols), or None."""
    if photos.gt is None:
        return None
    return {"gt_source": str(folder.gt_source), "primary": runs[0].label, "hypotheses": k,
            "selection": runs[0].selection,
            "methods": {r.label: score_named(photos.named(r), photos.gt, protocol="both",
                                             category="photos") for r in runs}}


def _viewer_runs(runs: list[MethodRun]) -> list[exports.ViewerRun]:
    """The methods that posed every camera the first one exported, on those cameras."""
    idx = torch.nonzero(runs[0].posed)[:, 0]
    shown = [r for r in runs if bool(r.posed[idx].all())]
    left_out = [r.label for r in runs if r not in shown]
    if left_out:
        warnings.warn(f"the viewer leaves out {left_out}: they did not pose every camera that "
                      f"{runs[0].label} posed", stacklevel=3)
    return [exports.ViewerRun(r.label, r.R_traj[:, idx], r.t_traj[:, idx]) for r in shown]


def _notes(runs: list[MethodRun], named: NamedCameras, photos: _Photos, label: str, k: int,
           steps: int, solver: str, score: dict | None, prior_scale: float = 1.0) -> list[str]:
    """The viewer's notes: what was posed, how, and the scores when there is ground truth."""
    scaled = "" if prior_scale == 1.0 else f" (prior draws scaled by {prior_scale:g})"
    notes = [f"{len(named)} of {len(photos.names)} photos of {label} posed by {runs[0].label}.",
             f"K = {k} hypotheses, {steps} {solver} steps; t = 0 is the prior{scaled}, t = 1 "
             f"the prediction (camera 0 = {named.names[0]} = reference)."]
    if score is not None:
        if len(photos.gt) == len(named):
            notes.append("Dashed: ground truth after a similarity alignment to the prediction.")
        for r in runs:
            pd = score["methods"][r.label].get("posediffusion", {}).get("metrics", {})
            if pd.get("AUC@30") is not None:
                notes.append(f"{r.label}: RRA@15 {pd['RRA@15']:.1f}, RTA@15 {pd['RTA@15']:.1f}, "
                             f"AUC@30 {pd['AUC@30']:.1f}.")
    return notes


def _facts(pred: Prediction) -> dict[str, Any]:
    """The prediction's scalar facts (timings, guidance and reconstruction counts) for
    ``prediction.json``; per-camera lists go to cameras.json."""
    skip = {"cameras_info", "focal_px", "principal_px", "spread_deg"}
    return {k: v for k, v in pred.extra.items()
            if k not in skip and (v is None or isinstance(v, str | int | float | bool | dict))}


def _prediction_facts(main: MethodRun, names: list[str], k: int, item: dict,
                      focal_guess: float, coincide: bool = False) -> dict[str, Any]:
    """The ``prediction`` entry of cameras.json: how the cameras were made (``coincide``: the
    exported method's K hypotheses coincide by construction, :meth:`Predictor.coinciding_draws`)."""
    learned = main.checkpoint is not None
    spread = ("per-camera spread: mean geodesic angle of the camera's relative rotations in the "
              "other hypotheses around the medoid's (degrees)")
    if coincide:
        spread += ("; at prior scale 0 one flow model's hypotheses start alike and coincide, so "
                   "this spread is no uncertainty")
    return {
        "method": main.label, "spec": main.spec, "checkpoint": main.checkpoint,
        "hypotheses": k,
        "selection": {"consensus": "consensus of K hypotheses (aligned onto their medoid and "
                      "averaged)", "medoid": "medoid of K hypotheses",
                      "single": "single sample"}[main.selection],
        "world_frame": f"camera {names[0]} = identity; translation scale is the method's "
                       "(arbitrary, not metric)",
        "intrinsics": ("not predicted: the model predicts extrinsics only. focal_px and "
                       "principal_px are the crop intrinsics the model was given ("
                       + ("from the ground truth" if not item["focal_guessed"] else
                          f"focal guess {focal_guess} x max(H, W), principal point at the "
                          "centre") + ") mapped back to the original photo size")
        if learned else "the intrinsics the photos were read with (see focal_guessed)",
        "uncertainty_deg": spread if main.spread_deg is not None else (
            "absent (K = 1)" if k == 1 else "absent: the method's K answers are copies"),
    }


def format_score(score: dict) -> str:
    """Text table of a ``score.json`` dict (every method, both protocols)."""
    parts = [f"ground truth: {score['gt_source']}"]
    for label, res in score["methods"].items():
        parts.append(f"== {label} ==")
        parts.append(format_table(res))
    return "\n".join(parts)
