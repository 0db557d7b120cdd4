"""Predict the cameras of a folder of photos and write every export (``quacamfm predict``).

:func:`predict_folder` reads any folder of photos with
:class:`~quacamfm.data.photos.PhotoFolder`, runs one or more trained models (K hypotheses each,
the flow recorded), and writes, **safely** (everything goes into a temporary directory that
is published into ``OUT`` only once complete, :func:`quacamfm.outputs.staged_output`: an
interrupted or failed run leaves no half-written export and an earlier ``OUT`` untouched; a
file in ``OUT`` is replaced only if an earlier export wrote it, every other file stays, and an
``OUT`` that is, contains or lies inside an input (the photos, their ground truth, the
checkpoint) is refused)::

    OUT/cameras.json        project JSON (quacamfm-cameras v1; conventions stated inside),
                            with per-camera uncertainty_deg when K > 1
    OUT/colmap/             cameras.txt, images.txt, empty points3D.txt (COLMAP text model)
    OUT/transforms.json     nerfstudio (file_path relative to OUT, pointing at the photos)
    OUT/viewer.html         offline 3-D viewer of the cameras and the flow (quacamfm.viz.viewer)
    OUT/figures/*.png       frustums from two viewpoints, flow trajectory per method
    OUT/score.json          only when the folder has ground truth (gt_cameras.npz,
                            transforms.json or a COLMAP model): both protocols, per method
    OUT/prediction.json     run facts: methods, checkpoints, K, steps, solver, seed, timings

Poses are ``cam_from_world`` in OpenCV axes, quaternions XYZW, in the model's canonical frame
(camera 0 = identity; the translation scale is the model's, arbitrary). With K > 1 the exported
cameras are, by default, the consensus of the K (``aggregate="consensus"``: every hypothesis
aligned onto the medoid and averaged, :func:`quacamfm.baselines.consensus.consensus_pose`) or
the medoid itself (``aggregate="medoid"``, :func:`quacamfm.baselines.uncertainty.
hypothesis_uncertainty`); ``uncertainty_deg`` is each camera's spread around the medoid. The
recorded flow shown is the medoid's, its last state replaced by the exported cameras.
Intrinsics are **not predicted**: the model only predicts extrinsics; the exported focal
length / principal point are the crop intrinsics the model was given (from the ground truth
when present, else the focal guess ``focal_guess * max(H, W)`` with the centre as principal
point), mapped back to the original photo size (to within the rounding of the centre crop).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from quacamfm.outputs import check_output_dir, list_files, relax_permissions, staged_output

__all__ = [
    "ASSETS_DIR",
    "DEFAULT_CHECKPOINT",
    "METHOD_NAMES",
    "SOLVERS",
    "default_checkpoint",
    "parse_method",
    "load_method",
    "MethodRun",
    "PredictResult",
    "crop_to_original_intrinsics",
    "predict_folder",
    "format_score",
]

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
#: file name of the embedded checkpoint (its config.json lies beside it)
DEFAULT_CHECKPOINT = "quacamfm_cpu.pt"
#: method names of the flow models: ``quacamfm`` is ``model.method="quacamfm"`` with the slerp
#: path, ``quacamfm-lerp`` the same with ``rotation_path="lerp"`` (or the baselines'
#: ``model.method="quacamfm-lerp"``); any other name must equal ``model.method``
METHOD_NAMES = ("quacamfm", "quacamfm-lerp")
SOLVERS = ("euler", "heun", "midpoint")
_EXPORT_MARKERS = ("cameras.json", "prediction.json")
#: files every export writes (checked against foreign files before any work)
_EXPORT_FILES = ("cameras.json", "colmap/cameras.txt", "colmap/images.txt",
                 "colmap/points3D.txt", "transforms.json", "viewer.html", "prediction.json")


def default_checkpoint(assets_dir: str | Path | None = None) -> Path:
    """The embedded checkpoint: ``assets/quacamfm_cpu.pt`` if present, else the only (or first
    by name) ``*.pt`` file in the assets folder; ``FileNotFoundError`` if there is none."""
    d = Path(assets_dir) if assets_dir is not None else ASSETS_DIR
    pref = d / DEFAULT_CHECKPOINT
    if pref.is_file():
        return pref
    found = sorted(d.glob("*.pt")) if d.is_dir() else []
    if not found:
        raise FileNotFoundError(
            f"no embedded checkpoint: {d} holds no {DEFAULT_CHECKPOINT} (or other *.pt file); "
            "pass --checkpoint RUN_DIR_or_FILE (train one with `quacamfm train`)")
    return found[0]


def parse_method(spec: str, checkpoint: str | Path | None) -> tuple[str, Path]:
    """``"NAME"`` or ``"NAME=CHECKPOINT"`` -> ``(name, checkpoint path)``; ``NAME`` alone uses
    ``checkpoint`` (or the embedded one)."""
    name, sep, path = str(spec).partition("=")
    name = name.strip().lower()
    if not name:
        raise ValueError(f"empty method name in {spec!r}")
    if sep and path.strip():
        ck = Path(path.strip())
    elif checkpoint is not None:
        ck = Path(checkpoint)
    else:
        ck = default_checkpoint()
    if not ck.exists():
        raise FileNotFoundError(f"checkpoint not found for method {name!r}: {ck}")
    return name, ck


def _register_baseline_models() -> None:
    """Make the baselines' model classes (quacamfm-lerp, posereg, diffusion) loadable."""
    try:
        from quacamfm.baselines import baseline_methods
        from quacamfm.models.methods import METHODS, register_method
    except ImportError:  # baselines not installed: only the built-in methods
        return
    try:
        extra = baseline_methods()
    except ImportError:
        return
    for k, cls in extra.items():
        if k not in METHODS:
            register_method(k, cls)


def _method_of(mcfg) -> str:
    method = str(getattr(mcfg, "method", "model"))
    if method == "quacamfm" and getattr(mcfg, "rotation_path", None) == "lerp":
        return "quacamfm-lerp"
    return method


def load_method(name: str, checkpoint: str | Path, device: str = "cpu"):
    """Load ``checkpoint`` (run directory or file) with
    :func:`quacamfm.training.load_checkpoint` and check it is a model of method ``name``
    (``ValueError`` naming the file otherwise; ``name="auto"`` takes the method the checkpoint
    holds). Returns ``(model, train_config, path, name)``."""
    from quacamfm.training.checkpoint import load_checkpoint, resolve_checkpoint_path

    path = resolve_checkpoint_path(checkpoint)
    _register_baseline_models()
    try:
        model, cfg = load_checkpoint(path, map_location=device)
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"checkpoint {path} is incompatible with this version of quacamfm: "
                         f"{type(exc).__name__}: {exc}") from exc
    held = _method_of(cfg.model)
    if name == "auto":  # no --method: name the method after the checkpoint's config
        name = held
    if held != name:
        raise ValueError(f"checkpoint {path} holds a {held!r} model (model.method="
                         f"{cfg.model.method!r}, rotation_path={cfg.model.rotation_path!r}), "
                         f"not method {name!r}")
    for attr in ("encode", "sample"):
        if not callable(getattr(model, attr, None)):
            raise ValueError(f"checkpoint {path}: model {type(model).__name__} has no {attr}()")
    return model, cfg, path, name


def crop_to_original_intrinsics(
    focal_crop: torch.Tensor, principal_crop: torch.Tensor, crop_size: int,
    original_hw: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Map intrinsics of the centred square crop (side ``crop_size`` px) back to the original
    photo ``(H, W)``: with ``m = min(H, W)``, ``f = f_crop m / S`` and
    ``p = p_crop m / S + ((W - m) / 2, (H - m) / 2)``. Shapes ``(N, 2)``."""
    hw = torch.as_tensor(original_hw, dtype=torch.float64)
    m = hw.min(dim=-1).values[:, None]
    s = m / float(crop_size)
    offset = torch.stack([(hw[:, 1] - m[:, 0]) / 2, (hw[:, 0] - m[:, 0]) / 2], -1)
    f = torch.as_tensor(focal_crop, dtype=torch.float64) * s
    p = torch.as_tensor(principal_crop, dtype=torch.float64) * s + offset
    return f, p


@dataclass
class MethodRun:
    """One method's result on the folder. Rotations cam_from_world, OpenCV axes.

    Attributes:
        label: method name; checkpoint: its file.
        R: ``(K, N, 3, 3)``, t: ``(K, N, 3)`` all hypotheses (canonical frame).
        medoid: index of the medoid hypothesis; spread_deg: ``(N,)`` (zeros when K = 1).
        R_export: ``(N, 3, 3)``, t_export: ``(N, 3)`` the exported cameras (the consensus or
            the medoid, canonical frame: camera 0 = identity); selection: which of the two
            (``"single"`` when K = 1).
        R_traj: ``(T, N, 3, 3)``, t_traj: ``(T, N, 3)`` the medoid's recorded flow, its last
            state the exported cameras (T = steps + 1; T = 1 when the model cannot record).
        time_s: wall time of encode + sampling.
    """

    label: str
    checkpoint: Path
    R: torch.Tensor
    t: torch.Tensor
    medoid: int
    spread_deg: torch.Tensor
    R_export: torch.Tensor
    t_export: torch.Tensor
    selection: str
    R_traj: torch.Tensor
    t_traj: torch.Tensor
    time_s: float
    config: dict = field(default_factory=dict)


@dataclass
class PredictResult:
    """What :func:`predict_folder` wrote and computed."""

    out: Path
    names: list[str]
    cameras: Any  # quacamfm.io.NamedCameras of the first method
    runs: list[MethodRun]
    score: dict | None
    files: list[str]
    time_s: float


def owned_files(out: Path) -> list[str] | None:
    """Relative paths of the files an earlier export in ``out`` wrote (from its
    ``prediction.json``); ``None`` when ``out`` holds no earlier export."""
    if not all((out / m).is_file() for m in _EXPORT_MARKERS):
        return None
    try:
        facts = json.loads((out / "prediction.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(facts, dict):
        return None
    if isinstance(facts.get("written"), list):
        return [str(f) for f in facts["written"]]
    files = [str(f) for f in facts.get("files", [])]  # exports written before "written"
    return ([f for f in files if not f.endswith("/")]
            + [f"{d}{n}" for d in files if d.endswith("/")
               for n in ("cameras.txt", "images.txt", "points3D.txt")])


def _check_out(out: Path, overwrite: bool, inputs) -> list[str] | None:
    owned = owned_files(out) if out.is_dir() else None
    check_output_dir(out, inputs=inputs, owned=owned, names=_EXPORT_FILES, overwrite=overwrite,
                     what="`quacamfm predict` export")
    return owned


def _sample(model, feats, k, gen, steps, solver):
    try:
        return model.sample(feats, k, gen, steps=steps, solver=solver, record=True)
    except TypeError:  # a model without trajectory recording
        return model.sample(feats, k, gen, steps=steps, solver=solver)


#: how the exported cameras are chosen from K > 1 hypotheses
AGGREGATES = ("consensus", "medoid")


def _run_method(label, model, path, item, k, steps, solver, seed, device,
                aggregate="consensus") -> MethodRun:
    from quacamfm.baselines.consensus import consensus_pose
    from quacamfm.baselines.uncertainty import hypothesis_uncertainty
    from quacamfm.geometry.canonical import to_reference_frame
    from quacamfm.geometry.quaternion import quat_to_rotmat

    dev = torch.device(device)
    images = torch.as_tensor(item["images"], dtype=torch.float32).to(dev)[None]
    gen = torch.Generator(device=dev).manual_seed(int(seed))
    t0 = time.perf_counter()
    with torch.no_grad():
        feats = model.encode(images)
        out = _sample(model, feats, k, gen, steps, solver)
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    elapsed = time.perf_counter() - t0
    R = out.R_cam_from_world[0].detach().to("cpu", torch.float64)
    t = out.t_cam_from_world[0].detach().to("cpu", torch.float64)
    if not (torch.isfinite(R).all() and torch.isfinite(t).all()):
        raise RuntimeError(f"method {label!r} ({path}) produced NaN or infinite poses")
    import roma

    R = roma.special_procrustes(R)  # float32 model output -> exact rotations in float64
    medoid, spread = hypothesis_uncertainty(R, t)
    if k > 1 and aggregate == "consensus":
        c = consensus_pose(R, t)
        R_exp, t_exp = to_reference_frame(c.R_cam_from_world, c.t_cam_from_world, ref=0)
        R_exp = roma.special_procrustes(R_exp)
    else:
        R_exp, t_exp = R[medoid], t[medoid]
    selection = aggregate if k > 1 else "single"
    q_traj = getattr(out, "q_traj", None)
    if q_traj is not None:
        q = q_traj[:, 0, medoid].detach().to("cpu", torch.float64)
        q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        R_traj = roma.special_procrustes(quat_to_rotmat(q))
        t_traj = out.tau_traj[:, 0, medoid].detach().to("cpu", torch.float64)
        R_traj[-1], t_traj[-1] = R_exp, t_exp
    else:
        R_traj, t_traj = R_exp[None], t_exp[None]
    return MethodRun(label, Path(path).resolve(), R, t, medoid, spread, R_exp, t_exp, selection,
                     R_traj, t_traj, elapsed,
                     {"rotation_path": getattr(model.cfg, "rotation_path", None),
                      "image_size": getattr(model.cfg, "image_size", None),
                      "backbone": getattr(model.cfg, "backbone", None)})


def _folder_label(folder: Path) -> str:
    return f"{folder.parent.name}/{folder.name}" if folder.name == "images" else folder.name


_relax_permissions = relax_permissions  # the name demo.py imports


def _thin(run: MethodRun, max_states: int = 61) -> dict[str, torch.Tensor]:
    """The recorded flow for the viewer, at most ``max_states`` states (first and last kept)."""
    T = run.R_traj.shape[0]
    if T <= max_states:
        return {"R": run.R_traj, "t": run.t_traj}
    idx = torch.linspace(0, T - 1, max_states).round().long().unique()
    return {"R": run.R_traj[idx], "t": run.t_traj[idx], "times": idx.double() / (T - 1)}


def _finalize_cameras_json(path: Path, facts: dict) -> None:
    obj = json.loads(path.read_text(encoding="utf-8"))
    obj.update(facts)
    from quacamfm.utils import atomic_write_json

    atomic_write_json(path, obj)


def predict_folder(
    photos: str | Path,
    out: str | Path,
    checkpoint: str | Path | None = None,
    methods: list[str] | None = None,
    hypotheses: int = 1,
    steps: int = 30,
    solver: str = "euler",
    seed: int = 0,
    device: str = "cpu",
    progress: bool = True,
    overwrite: bool = False,
    aggregate: str = "consensus",
    max_side: int = 1024,
    focal_guess: float = 1.2,
    thumb_px: int = 96,
    write_figures: bool = True,
) -> PredictResult:
    """Predict the cameras of the photos in ``photos`` and write the exports under ``out``.

    Args:
        photos: folder of photos (see :class:`~quacamfm.data.photos.PhotoFolder`).
        out: export folder: absent, empty or an earlier export (``overwrite``: any folder;
            its files that no earlier export wrote are kept and never replaced). Refused when
            it is, contains or lies inside the photo folder, its ground truth or a checkpoint.
        checkpoint: run directory or checkpoint file; default the embedded one.
        methods: by default the method the checkpoint holds; each ``NAME`` (uses
            ``checkpoint``) or ``NAME=CHECKPOINT``; ``NAME`` is ``quacamfm``, ``quacamfm-lerp``
            or a registered model method. The first is exported; all are shown in the viewer
            and scored.
        hypotheses: K samples per method (K > 1: per-camera uncertainty, and the exported
            cameras chosen by ``aggregate``).
        aggregate: ``"consensus"`` (the K aligned onto their medoid and averaged) or
            ``"medoid"`` (the medoid hypothesis); used when K > 1.
        steps, solver, seed, device: flow integration and randomness.
        progress: tqdm bar on stderr.
    Raises:
        FileNotFoundError / ValueError naming the folder, photo, checkpoint or value at fault;
        nothing is written then.
    """
    from tqdm.auto import tqdm

    from quacamfm.data.photos import PhotoFolder
    from quacamfm.io import NamedCameras, write_cameras
    from quacamfm.io.named import cameras_from_arrays
    from quacamfm.utils import atomic_write_json

    t_start = time.perf_counter()
    photos, out = Path(photos), Path(out)
    if int(hypotheses) != hypotheses or hypotheses < 1:
        raise ValueError(f"--hypotheses must be a positive integer, got {hypotheses!r}")
    if int(steps) != steps or steps < 1:
        raise ValueError(f"--steps must be a positive integer, got {steps!r}")
    if solver not in SOLVERS:
        raise ValueError(f"--solver must be one of {SOLVERS}, got {solver!r}")
    if aggregate not in AGGREGATES:
        raise ValueError(f"--aggregate must be one of {AGGREGATES}, got {aggregate!r}")
    if str(device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: CUDA is not available on this machine")
    if str(device) != "cpu" and not str(device).startswith("cuda"):
        raise ValueError(f"--device must be 'cpu' or 'cuda[:i]', got {device!r}")
    probe = PhotoFolder(photos, image_size=1, max_side=max_side, focal_guess=focal_guess)
    specs = [parse_method(s, checkpoint) for s in (methods or ["auto"])]
    owned = _check_out(out, overwrite, [probe.folder, probe.gt_source, photos]
                       + [ck for _, ck in specs])

    bar = tqdm(total=len(specs) * 2 + 2, desc="predict", unit="stage", disable=not progress)
    loaded = []
    for name, ck in specs:
        bar.set_postfix_str(f"load {name}")
        model, cfg, path, label = load_method(name, ck, device)
        loaded.append((label, model, cfg, path))
        bar.update(1)
    labels = [x[0] for x in loaded]
    if len(set(labels)) != len(labels):
        raise ValueError(f"each method may be given once, got {labels}")
    bar.set_postfix_str("photos")
    items: dict[int, dict] = {}
    folders: dict[int, PhotoFolder] = {}
    for _, model, _cfg, _p in loaded:
        size = int(model.cfg.image_size)
        if size not in items:
            folders[size] = PhotoFolder(photos, image_size=size, max_side=max(max_side, size),
                                        focal_guess=focal_guess, allow_partial_gt=True)
            items[size] = folders[size][0]
    bar.update(1)
    runs: list[MethodRun] = []
    for name, model, _cfg, path in loaded:
        bar.set_postfix_str(f"flow {name}")
        item = items[int(model.cfg.image_size)]
        runs.append(_run_method(name, model, path, item, int(hypotheses), int(steps), solver,
                                seed, device, aggregate))
        bar.update(1)

    first = items[int(loaded[0][1].cfg.image_size)]
    folder = folders[int(loaded[0][1].cfg.image_size)]
    paths = [Path(p) for p in first["paths"]]
    names = [p.name for p in paths]
    n = len(names)
    ohw = first["original_hw"].to(torch.float64)
    focal, principal = crop_to_original_intrinsics(
        first["focal_px"], first["principal_px"], int(first["images"].shape[-1]), ohw)
    main = runs[0]
    k = int(hypotheses)
    unc = main.spread_deg if k > 1 else None
    named = NamedCameras(names, cameras_from_arrays(main.R_export, main.t_export,
                                                    focal, principal, ohw),
                         uncertainty_deg=unc)
    gt_named = folder.partial_ground_truth  # ground truth of some photos only: scores those
    score = None
    if "R_cam_from_world" in first:
        gt_named = NamedCameras(names, cameras_from_arrays(
            first["R_cam_from_world"], first["t_cam_from_world"], focal, principal, ohw))
    if gt_named is not None:
        from quacamfm.evaluation.score import score_named

        score = {"gt_source": str(folder.gt_source), "primary": main.label,
                 "hypotheses": k, "selection": main.selection,
                 "methods": {}}
        for r in runs:
            pn = NamedCameras(names, cameras_from_arrays(r.R_export, r.t_export, focal,
                                                         principal, ohw))
            score["methods"][r.label] = score_named(pn, gt_named, protocol="both",
                                                    category="photos")

    bar.set_postfix_str("export")
    files = []
    with staged_output(out, owned or ()) as tmp:
        write_cameras(tmp / "cameras.json", named, fmt="json")
        _finalize_cameras_json(tmp / "cameras.json", {
            "prediction": {
                "method": main.label, "checkpoint": str(main.checkpoint), "hypotheses": k,
                "selection": {"consensus": "consensus of K hypotheses (aligned onto their "
                              "medoid and averaged)", "medoid": "medoid of K hypotheses",
                              "single": "single sample"}[main.selection],
                "world_frame": f"camera 0 ({names[0]}) = identity; translation scale is the "
                               "model's (arbitrary, not metric)",
                "intrinsics": "not predicted: the model predicts extrinsics only. focal_px and "
                              "principal_px are the crop intrinsics the model was given ("
                              + ("from the ground truth" if not first["focal_guessed"] else
                                 f"focal guess {focal_guess} x max(H, W), principal point at "
                                 "the centre") + ") mapped back to the original photo size",
                "uncertainty_deg": ("per-camera spread: mean geodesic angle of the camera's "
                                    "relative rotations in the other hypotheses around the "
                                    "medoid's (degrees)") if k > 1 else "absent (K = 1)",
            }})
        spaced = [nm for nm in names if any(c.isspace() for c in nm)]
        if spaced:  # only COLMAP's text format cannot hold them: the other exports are written
            import warnings

            warnings.warn(f"colmap/ is not written: COLMAP text models cannot hold image names "
                          f"with whitespace ({spaced[:3]}); rename those photos to get it",
                          stacklevel=2)
        else:
            write_cameras(tmp / "colmap", named, fmt="colmap")
        rel = os.path.relpath(folder.folder.resolve(), out.resolve())
        from quacamfm.io.nerfstudio import write_transforms_json

        write_transforms_json(tmp / "transforms.json", named, image_dir=rel.replace(os.sep, "/"))
        files += ["cameras.json", *([] if spaced else ["colmap/"]), "transforms.json"]

        from quacamfm.viz.viewer import thumbnail_data_uri, write_viewer

        thumbs = [thumbnail_data_uri(p, thumb_px) for p in paths]
        label = _folder_label(folder.folder)
        notes = [f"{n} photos of {label}.", f"K = {k} hypotheses, {steps} {solver} "
                 "steps; t = 0 is the prior, t = 1 the prediction (camera 0 = reference)."]
        gt_pose = None if gt_named is None or len(gt_named) != n else (
            gt_named.cameras.R_cam_from_world, gt_named.cameras.t_cam_from_world)
        if gt_named is not None:
            if gt_pose is not None:
                notes.append("Dashed: ground truth after a similarity alignment to the "
                             "prediction.")
            for r in runs:
                pd = score["methods"][r.label].get("posediffusion", {}).get("metrics", {})
                if pd.get("AUC@30") is not None:
                    notes.append(f"{r.label}: RRA@15 {pd['RRA@15']:.1f}, RTA@15 "
                                 f"{pd['RTA@15']:.1f}, AUC@30 {pd['AUC@30']:.1f}.")
        write_viewer(tmp / "viewer.html", names, {r.label: _thin(r) for r in runs},
                     focal, principal, ohw, thumbs, gt=gt_pose, uncertainty_deg=unc,
                     title=f"QuacamFM: {label}", notes=notes)
        files.append("viewer.html")
        if write_figures:
            from quacamfm.viz.figures import plot_frustums, plot_trajectory

            (tmp / "figures").mkdir()
            plot_frustums(tmp / "figures" / "frustums.png", main.R_export,
                          main.t_export, focal, principal, ohw, gt=gt_pose,
                          title=f"{main.label}: {label}", names=names)
            files.append("figures/frustums.png")
            for r in runs:
                if r.R_traj.shape[0] > 1:
                    fn = f"trajectory_{r.label}.png" if len(runs) > 1 else "trajectory.png"
                    plot_trajectory(tmp / "figures" / fn, r.R_traj, r.t_traj,
                                    title=f"{r.label} flow: {label}")
                    files.append(f"figures/{fn}")
        if score is not None:
            atomic_write_json(tmp / "score.json", score)
            files.append("score.json")
        total = time.perf_counter() - t_start
        atomic_write_json(tmp / "prediction.json", {
            "photos": str(folder.folder), "num_photos": n, "names": names,
            "hypotheses": k, "aggregate": aggregate, "steps": int(steps), "solver": solver,
            "seed": int(seed),
            "device": str(device), "focal_guessed": bool(first["focal_guessed"]),
            "methods": [{"label": r.label, "checkpoint": str(r.checkpoint), "medoid": r.medoid,
                         "selection": r.selection, "time_s": r.time_s, "config": r.config}
                        for r in runs],
            "time_total_s": total, "files": files,
            "written": sorted([*list_files(tmp), "prediction.json"]),
        })
        files.append("prediction.json")
    bar.update(1)
    bar.close()
    return PredictResult(out, names, named, runs, score, files, time.perf_counter() - t_start)


def format_score(score: dict) -> str:
    """Text table of a ``score.json`` dict (every method, both protocols)."""
    from quacamfm.evaluation.score import format_table

    parts = [f"ground truth: {score['gt_source']}"]
    for label, res in score["methods"].items():
        parts.append(f"== {label} ==")
        parts.append(format_table(res))
    return "\n".join(parts)
