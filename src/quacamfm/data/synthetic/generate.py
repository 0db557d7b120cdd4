"""Write a synthetic dataset in the exact CO3Dv2 on-disk layout (see PROTOCOL.md).

Layout under the dataset root ``OUT`` (all paths inside annotations are relative to ``OUT``)::

    OUT/synth_meta.json
    OUT/<category>/frame_annotations.jgz        gzipped JSON list, one dict per frame
    OUT/<category>/sequence_annotations.jgz     gzipped JSON list, one dict per sequence
    OUT/<category>/set_lists/set_lists_fewview_dev.json   {"train", "val", "test"}
    OUT/<category>/set_lists/set_lists_fewview_test.json  (the same lists)
    OUT/<category>/<sequence>/images/frameXXXXXX.jpg
    OUT/<category>/<sequence>/masks/frameXXXXXX.png       uint8 0/255

Frame numbers start at 0 and the file of frame ``i`` is ``frame{i+1:06d}`` (as in CO3D); read the
path from the annotation. ``depth`` is ``null`` (no depth maps), ``point_cloud`` is ``null`` and
``video.path`` is ``null`` (no video file); ``meta`` is ``{}``. Cameras are stored as PyTorch3D
row-vector ``R``, ``T`` with isotropic NDC intrinsics (``"ndc_isotropic"``), converted from the
internal OpenCV cameras by :meth:`Cameras.to_pytorch3d`.

Everything is a function of ``(preset, seed)``: sequence ``j`` of category ``c`` draws from
``numpy.random.default_rng(SeedSequence([seed, ALL_CATEGORIES.index(c), j]))``, rendering runs
single-threaded and gzip headers carry no time stamp, so the same seed gives byte-identical files
whatever the number of workers.
"""

from __future__ import annotations

import gzip
import io
import json
import multiprocessing
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageFilter
from tqdm.auto import tqdm

from quacamfm.geometry.cameras import Cameras
from quacamfm.io.named import NamedCameras
from quacamfm.io.re10k import write_re10k_cameras
from quacamfm.outputs import check_output_dir, staged_output

from .presets import SynthPreset, get_preset
from .procedural import PROCEDURAL_CATEGORIES, WALK_CATEGORIES, procedural_sequence
from .render import Scene, render_view, single_thread
from .shapes import ALL_CATEGORIES, SYMMETRIC_CATEGORIES, build_scene
from .trajectory import orbit_cameras

__all__ = ["SequenceSpec", "make_sequence", "split_of", "generate_dataset", "write_jgz",
           "dataset_files", "category_code", "photometric"]


@dataclass
class SequenceSpec:
    """One drawn sequence: its name, scene, cameras ``(N,)`` (OpenCV) and quality score."""

    category: str
    index: int
    name: str
    scene: Scene
    cameras: Cameras
    viewpoint_quality_score: float
    info: dict


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} must be a non-negative integer")
    return int(seed)


def category_code(category: str) -> int:
    """The category's number in sequence names and seeds: its index in
    :data:`ALL_CATEGORIES` (version 1.0) or 100 + its index in :data:`PROCEDURAL_CATEGORIES`."""
    if category in ALL_CATEGORIES:
        return ALL_CATEGORIES.index(category)
    if category in PROCEDURAL_CATEGORIES:
        return 100 + PROCEDURAL_CATEGORIES.index(category)
    raise ValueError(f"unknown synthetic category {category!r}; known: "
                     f"{list(ALL_CATEGORIES) + list(PROCEDURAL_CATEGORIES)}")


def _photometric_params(rng: np.random.Generator, preset: SynthPreset) -> dict:
    lo, hi = preset.jpeg_quality_range
    return {
        "gamma": float(np.exp(rng.uniform(np.log(0.75), np.log(1.33)))),
        "contrast": float(rng.uniform(0.7, 1.3)),
        "brightness": float(rng.uniform(0.7, 1.3)),
        "saturation": float(rng.uniform(0.5, 1.5)),
        "blur_sigma": float(0.0 if rng.uniform() < 0.6 else rng.uniform(0.3, 1.2)),
        "noise_std": float(rng.uniform(0.0, 0.025)),
        "exposure_jitter": 0.07,
        "jpeg_quality": int(rng.integers(lo, hi + 1)),
        "noise_seed": int(rng.integers(0, 2**31 - 1)),
    }


def photometric(rgb: np.ndarray, params: dict, frame: int) -> np.ndarray:
    """Apply the sequence's photometric ``params`` (from the preset's generator) to frame
    ``frame``'s ``rgb (H, W, 3)`` uint8 -> uint8; deterministic in ``(params, frame)``."""
    rng = np.random.default_rng([params["noise_seed"], int(frame)])
    x = (rgb.astype(np.float64) / 255.0) ** params["gamma"]
    x = (x - 0.5) * params["contrast"] + 0.5
    j = params["exposure_jitter"]
    x = x * params["brightness"] * rng.uniform(1 - j, 1 + j)
    gray = x.mean(axis=-1, keepdims=True)
    x = gray + (x - gray) * params["saturation"]
    x = np.clip(x, 0.0, 1.0)
    if params["blur_sigma"] > 0:
        img = Image.fromarray((x * 255 + 0.5).astype(np.uint8))
        x = np.asarray(img.filter(ImageFilter.GaussianBlur(params["blur_sigma"])),
                       dtype=np.float64) / 255.0
    x = x + rng.normal(0.0, params["noise_std"], x.shape)
    return (np.clip(x, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def make_sequence(preset: SynthPreset, seed: int, category: str, index: int) -> SequenceSpec:
    """Draw sequence ``index`` of ``category`` (deterministic in ``seed``; no files written)."""
    seed = _check_seed(seed)
    ci = category_code(category)
    if (preset.kind == "procedural") != (category in PROCEDURAL_CATEGORIES):
        raise ValueError(f"category {category!r} does not belong to a {preset.kind!r} preset")
    rng = np.random.default_rng(np.random.SeedSequence([seed, ci, int(index)]))
    if preset.kind == "procedural":
        code = int(rng.integers(0, 100000))
        hw = preset.image_hw
        if preset.image_hw_choices:
            hw = tuple(preset.image_hw_choices[int(rng.integers(len(preset.image_hw_choices)))])
        scene, cams, info = procedural_sequence(category, rng, preset.num_frames, hw,
                                                preset.deform, **preset.object_capture())
        if preset.photometric:
            info["photometric"] = _photometric_params(rng, preset)
        name = f"{ci + 1:03d}_{int(index):05d}_{code:05d}"
        return SequenceSpec(category, int(index), name, scene, cams, 1.0, info)
    code = int(rng.integers(0, 100000))
    low = bool(rng.uniform() < preset.low_quality_fraction)
    score = round(float(rng.uniform(0.05, 0.45)), 4) if low else 1.0
    scene = build_scene(category, rng)
    cams, info = orbit_cameras(
        scene.center,
        scene.radius,
        preset.num_frames,
        preset.image_hw,
        rng,
        focal_ndc_range=preset.focal_ndc_range,
        fill_range=preset.fill_range,
        elevation_deg_range=preset.elevation_deg_range,
        sweep_turns_range=(
            preset.low_quality_sweep_turns_range if low else preset.sweep_turns_range
        ),
        jitter_scale=preset.low_quality_jitter if low else 1.0,
    )
    name = f"{ci + 1:03d}_{int(index):05d}_{code:05d}"
    return SequenceSpec(category, int(index), name, scene, cams, score, info)


def split_of(preset: SynthPreset, index: int, n: int, category: str | None = None) -> str:
    """``"train"``, ``"val"`` or ``"test"`` for sequence ``index`` of ``n`` in a category:
    the last ``round(test_fraction n)`` (at least 1 when ``n >= 2``) are test, the
    ``round(val_fraction n)`` before them val; every sequence of an unseen ``category`` is test
    when the preset says ``unseen_test_only``."""
    if preset.unseen_test_only and category in preset.unseen_categories:
        return "test"
    n_test = 0 if n < 2 else max(1, round(preset.test_fraction * n))
    n_val = min(round(preset.val_fraction * n), max(n - n_test - 1, 0))
    if index >= n - n_test:
        return "test"
    if index >= n - n_test - n_val:
        return "val"
    return "train"


def write_jgz(path: Path, obj) -> None:
    """Gzipped JSON without a time stamp or file name in the header (reproducible bytes)."""
    buf = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0) as gz:
        gz.write(json.dumps(obj).encode("utf-8"))
    Path(path).write_bytes(buf.getvalue())


def _write_sequence(root: str, preset: SynthPreset, seed: int, category: str, index: int):
    """Render and write one sequence under ``root``; return (frame annotations, sequence annot)."""
    spec = make_sequence(preset, seed, category, index)
    p3d = spec.cameras.to_pytorch3d()
    H, W = (int(x) for x in spec.cameras.image_hw[0].tolist())
    photo = spec.info.get("photometric")
    quality = photo["jpeg_quality"] if photo else preset.jpeg_quality
    rel = f"{category}/{spec.name}"
    (Path(root) / rel / "images").mkdir(parents=True, exist_ok=True)
    (Path(root) / rel / "masks").mkdir(parents=True, exist_ok=True)
    frames = []
    for i in range(preset.num_frames):
        rgb, mask = render_view(spec.scene, spec.cameras[i])
        if photo:
            rgb = photometric(rgb, photo, i)
        img_path = f"{rel}/images/frame{i + 1:06d}.jpg"
        mask_path = f"{rel}/masks/frame{i + 1:06d}.png"
        Image.fromarray(rgb).save(Path(root) / img_path, quality=quality)
        Image.fromarray(mask.astype(np.uint8) * 255).save(Path(root) / mask_path)
        frames.append({
            "sequence_name": spec.name,
            "frame_number": i,
            "frame_timestamp": i / preset.fps,
            "image": {"path": img_path, "size": [H, W]},
            "depth": None,
            "mask": {"path": mask_path, "mass": float(mask.sum())},
            "viewpoint": {
                "R": p3d["R"][i].tolist(),
                "T": p3d["T"][i].tolist(),
                "focal_length": p3d["focal_ndc"][i].tolist(),
                "principal_point": p3d["principal_ndc"][i].tolist(),
                "intrinsics_format": "ndc_isotropic",
            },
            "meta": {},
        })
    seq = {
        "sequence_name": spec.name,
        "category": category,
        "video": {"path": None, "length": preset.num_frames / preset.fps},
        "point_cloud": None,
        "viewpoint_quality_score": spec.viewpoint_quality_score,
    }
    re10k = None
    if category in WALK_CATEGORIES and split_of(preset, index, preset.sequences_for(category),
                                                category) == "test":
        re10k = _write_re10k(Path(root), spec, frames, preset.fps)
    return category, index, frames, seq, re10k


#: where walk-through test sequences are also written in the RealEstate10K layout
RE10K_DIR = "re10k"


def _write_re10k(root: Path, spec: SequenceSpec, frames: list[dict], fps: float) -> list[str]:
    """The RealEstate10K form of a sequence: ``re10k/test/<seq>.txt`` (camera file) and
    ``re10k/test_images/<seq>/<timestamp>.jpg`` (copies of the frames); returns the paths."""
    stamps = [str(int(round(f["frame_number"] / fps * 1e6))) for f in frames]
    txt = f"{RE10K_DIR}/test/{spec.name}.txt"
    img_dir = root / RE10K_DIR / "test_images" / spec.name
    img_dir.mkdir(parents=True, exist_ok=True)
    (root / RE10K_DIR / "test").mkdir(parents=True, exist_ok=True)
    named = NamedCameras(names=[f"{s}.jpg" for s in stamps], cameras=spec.cameras)
    write_re10k_cameras(root / txt, named, url=f"synthetic://quacamfm/{spec.name}")
    out = [txt]
    for f, s in zip(frames, stamps, strict=True):
        rel = f"{RE10K_DIR}/test_images/{spec.name}/{s}.jpg"
        (root / rel).write_bytes((root / f["image"]["path"]).read_bytes())
        out.append(rel)
    return out


def dataset_files(root: str | os.PathLike) -> list[str] | None:
    """Relative paths of the files an earlier :func:`generate_dataset` wrote under ``root``
    (from its ``synth_meta.json`` and annotations); ``None`` if ``root`` holds no synthetic
    dataset."""
    root = Path(root)
    try:
        meta = json.loads((root / "synth_meta.json").read_text(encoding="utf-8"))
        cats = list(meta["num_sequences"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    files = ["synth_meta.json"]
    for c in cats:
        files += [f"{c}/frame_annotations.jgz", f"{c}/sequence_annotations.jgz",
                  f"{c}/set_lists/set_lists_fewview_dev.json",
                  f"{c}/set_lists/set_lists_fewview_test.json"]
        try:
            with gzip.open(root / c / "frame_annotations.jgz", "rt", encoding="utf-8") as fh:
                frames = json.load(fh)
            files += [str(f[k]["path"]) for f in frames for k in ("image", "mask")]
        except (OSError, ValueError, KeyError, TypeError, EOFError):
            continue
    files += [str(f) for f in meta.get("re10k_files", [])]
    return files


def _task(args):
    return _write_sequence(*args)


def _init_worker() -> None:
    torch.set_num_threads(1)


def generate_dataset(
    out_dir: str | os.PathLike,
    preset: str | SynthPreset = "tiny",
    seed: int = 0,
    workers: int = 1,
    *,
    overwrite: bool = False,
    progress: bool = True,
    **overrides,
) -> Path:
    """Generate a synthetic CO3Dv2-format dataset at ``out_dir`` and return its path.

    Args:
        out_dir: dataset root; must not exist or be empty unless ``overwrite``.
        preset: ``"tiny"``, ``"small"``, ``"default"`` or a :class:`SynthPreset`.
        seed: non-negative integer; same seed and preset give byte-identical files.
        workers: processes rendering sequences (``1``: in this process).
        overwrite: write into a non-empty ``out_dir`` once the new dataset is complete: the
            files of an earlier synthetic dataset there are replaced (or removed, when the new
            one does not write them again); any other file is kept, and one the new dataset
            would have to replace is refused before any rendering.
        progress: show a tqdm bar.
        **overrides: preset fields, or ``categories`` / ``num_sequences`` (see
            :func:`~quacamfm.data.synthetic.presets.get_preset`).

    Everything is written in a temporary directory and published into ``out_dir`` at the end
    (:func:`quacamfm.outputs.staged_output`), so an interrupted run leaves ``out_dir`` as it was.
    """
    p = get_preset(preset, **overrides)
    seed = _check_seed(seed)
    if int(workers) < 1:
        raise ValueError(f"workers={workers} (--workers) must be >= 1")
    out = Path(out_dir)
    if not p.categories:
        raise ValueError("the preset selects no categories")
    counts = {c: p.sequences_for(c) for c in p.categories}
    tasks = [(c, j) for c in p.categories for j in range(counts[c])]
    if not tasks:
        raise ValueError(f"the preset selects no sequences ({counts}); give --num-sequences N "
                         "with N >= 1")
    owned = dataset_files(out) if out.is_dir() else None
    check_output_dir(out, owned=owned, overwrite=overwrite, flag="OUT",
                     names=["synth_meta.json"], what="synthetic dataset")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ValueError(f"OUT {out} is not empty (an earlier synthetic dataset is replaced only "
                         "with --overwrite; other files are kept then)")
    with staged_output(out, owned or (), flag="OUT") as tmp:
        results: dict[str, dict[int, tuple]] = {c: {} for c in p.categories}
        bar = tqdm(total=len(tasks), desc="synth", unit="seq", disable=not progress)
        args = [(str(tmp), p, seed, c, j) for c, j in tasks]
        if int(workers) == 1:
            with single_thread():
                for a in args:
                    c, j, frames, seq, re10k = _write_sequence(*a)
                    results[c][j] = (frames, seq, re10k)
                    bar.update(1)
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(int(workers), initializer=_init_worker) as pool:
                for c, j, frames, seq, re10k in pool.imap_unordered(_task, args):
                    results[c][j] = (frames, seq, re10k)
                    bar.update(1)
        bar.close()
        splits_summary = {}
        re10k_files: list[str] = []
        for c in p.categories:
            cdir = tmp / c
            cdir.mkdir(parents=True, exist_ok=True)
            n = counts[c]
            frames_all, seqs = [], []
            lists: dict[str, list] = {"train": [], "val": [], "test": []}
            for j in range(n):
                frames, seq, re10k = results[c][j]
                frames_all.extend(frames)
                seqs.append(seq)
                re10k_files += re10k or []
                lists[split_of(p, j, n, c)].extend(
                    [f["sequence_name"], f["frame_number"], f["image"]["path"]] for f in frames
                )
            write_jgz(cdir / "frame_annotations.jgz", frames_all)
            write_jgz(cdir / "sequence_annotations.jgz", seqs)
            (cdir / "set_lists").mkdir(exist_ok=True)
            for subset in ("fewview_dev", "fewview_test"):
                (cdir / "set_lists" / f"set_lists_{subset}.json").write_text(json.dumps(lists))
            splits_summary[c] = {k: sorted({e[0] for e in v}) for k, v in lists.items()}
        meta = {
            "generator": "quacamfm.data.synthetic",
            "version": p.version,
            "preset": p.name,
            "seed": seed,
            "params": p.to_dict(),
            "seen_categories": list(p.seen_categories),
            "unseen_categories": list(p.unseen_categories),
            "symmetric_categories": [c for c in p.categories if c in SYMMETRIC_CATEGORIES],
            "num_sequences": counts,
            "splits": splits_summary,
            "world_up": "+Y",
            "ground_plane": "y = 0",
            "camera_convention": "PyTorch3D row vectors (X_cam = X_world R + T), ndc_isotropic",
            "frame_numbering": "frame_number i (from 0) is stored as frame{i+1:06d}.jpg/.png",
            "depth": "null (no depth maps); video.path and point_cloud are null",
            "set_lists": "fewview_dev and fewview_test hold the same train/val/test lists",
        }
        if p.kind == "procedural":
            meta["symmetric_categories"] = []
            meta["heldout_style_categories"] = list(p.unseen_categories)
            meta["re10k_root"] = RE10K_DIR
            meta["re10k_files"] = sorted(re10k_files)
            meta["notes"] = ("procedural (version 2.0): seen categories are capture types with "
                             "a new object or scene per sequence; unseen = the held-out "
                             "renderer style (test split only); walk-through test sequences "
                             f"are also under {RE10K_DIR}/ in the RealEstate10K layout")
        (tmp / "synth_meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out
