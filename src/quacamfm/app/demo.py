"""``quacamfm demo``: an end-to-end run on a fresh install, without any download.

Without ``photos``: renders a few small synthetic sequences (the embedded ray caster,
:func:`quacamfm.data.synthetic.make_sequence` + :func:`~quacamfm.data.synthetic.render_view`,
seeded), writes each as a photo folder with its ground truth (``transforms.json``), predicts
it with the embedded checkpoint (or ``checkpoint``) through
:func:`quacamfm.app.predict.predict_folder`,
scores it with both protocols and writes the viewer and figures. Layout::

    OUT/data/<sequence>/images/*.jpg + transforms.json     the rendered inputs and ground truth
    OUT/<sequence>/                                         predict exports (viewer.html, ...)
    OUT/summary.json                                        per-sequence and mean metrics

Everything is written into a staging folder and published into ``OUT`` at the end
(:func:`quacamfm.outputs.staged_output`): only files an earlier demo wrote (listed in its
``summary.json``) are ever replaced. With ``photos`` it is ``quacamfm predict PHOTOS --out OUT``
(``quacamfm-sfm`` when its extras are installed).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from PIL import Image

from quacamfm.data.synthetic import get_preset, make_sequence, render_view
from quacamfm.data.synthetic.shapes import ALL_CATEGORIES
from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.io import NamedCameras, write_cameras
from quacamfm.outputs import check_output_dir, list_files, staged_output
from quacamfm.utils import atomic_write_json, read_json

from .predict import method_specs, predict_folder

__all__ = ["DEMO_CATEGORIES", "write_demo_sequences", "run_demo"]

#: categories of the demo sequences (seen and unseen shapes)
DEMO_CATEGORIES = ("synth_mug", "synth_chair", "synth_ball", "synth_car", "synth_vase")

#: offset of the scene seeds of the demo: the synthetic training data uses seed 0 (presets'
#: default), so the demo's objects and camera paths are never ones the model was trained on
DEMO_SCENE_SEED_OFFSET = 90_210


def write_demo_sequences(
    root: str | Path, num_sequences: int = 3, num_frames: int = 8, seed: int = 0,
    image_hw: tuple[int, int] = (144, 192),
) -> list[Path]:
    """Render ``num_sequences`` synthetic sequences as photo folders under ``root``; returns
    the folders (each ``images/frameXXXXXX.jpg`` + ``transforms.json`` ground truth).

    The image size defaults to the ``default`` synthetic preset's; scenes are drawn with seed
    ``seed + DEMO_SCENE_SEED_OFFSET`` so that they are held out from the training data."""
    if not 1 <= int(num_sequences) <= 20:
        raise ValueError(f"num_sequences must be in 1..20, got {num_sequences}")
    if not 2 <= int(num_frames) <= 30:
        raise ValueError(f"num_frames must be in 2..30, got {num_frames}")
    cats = [c for c in DEMO_CATEGORIES if c in ALL_CATEGORIES] or list(ALL_CATEGORIES)
    preset = get_preset("tiny", image_hw=tuple(image_hw), num_frames=int(num_frames),
                        low_quality_fraction=0.0)
    root = Path(root)
    folders = []
    for j in range(int(num_sequences)):
        cat = cats[j % len(cats)]
        spec = make_sequence(preset, int(seed) + DEMO_SCENE_SEED_OFFSET, cat, j // len(cats))
        d = root / f"{cat}_{spec.name}"
        (d / "images").mkdir(parents=True, exist_ok=False)
        names = []
        for i in range(int(num_frames)):
            rgb, _ = render_view(spec.scene, spec.cameras[i])
            name = f"frame{i + 1:06d}.jpg"
            Image.fromarray(rgb).save(d / "images" / name, quality=92)
            names.append(name)
        write_cameras(d / "transforms.json", NamedCameras(names, spec.cameras), fmt="transforms")
        folders.append(d)
    return folders


def _mean(vals: list[float | None]) -> float | None:
    v = [x for x in vals if x is not None]
    return sum(v) / len(v) if v else None


def run_demo(
    out: str | Path = "demo_out",
    checkpoint: str | Path | None = None,
    photos: str | Path | None = None,
    num_sequences: int = 3,
    num_frames: int = 8,
    seed: int = 0,
    hypotheses: int = 1,
    steps: int = 30,
    solver: str = DEFAULT_SOLVER,
    device: str = "cpu",
    methods: list[str] | None = None,
    progress: bool = True,
    overwrite: bool = False,
    aggregate: str = "consensus",
) -> dict[str, Any]:
    """Run the demo (see the module docstring); returns the summary dict (also written to
    ``OUT/summary.json`` for the synthetic demo)."""
    out = Path(out)
    kw = dict(checkpoint=checkpoint, methods=methods, hypotheses=hypotheses, steps=steps,
              solver=solver, seed=seed, device=device, progress=progress, aggregate=aggregate)
    if photos is not None:
        res = predict_folder(photos, out, overwrite=overwrite, prefer_sfm=True, **kw)
        return {"out": str(out), "photos": str(photos), "viewer": str(out / "viewer.html"),
                "score": res.score, "results": [res]}
    owned = _owned(out)
    check_output_dir(out, owned=owned, names=["summary.json"], overwrite=overwrite,
                     what="`quacamfm demo` output")
    method_specs(methods, checkpoint, int(hypotheses), aggregate)  # bad specs fail before work
    t0 = time.perf_counter()
    rows = []
    results = []
    with staged_output(out, owned or ()) as tmp:
        folders = write_demo_sequences(tmp / "data", num_sequences, num_frames, seed)
        for d in folders:
            res = predict_folder(d, tmp / d.name, **kw)
            results.append(res)
            row: dict[str, Any] = {"sequence": d.name, "viewer": f"{d.name}/viewer.html"}
            for label, sc in (res.score or {}).get("methods", {}).items():
                row[label] = {"posediffusion": sc["posediffusion"]["metrics"],
                              "relpose": sc["relpose"]["metrics"],
                              "time_s": next(r.time_s for r in res.runs if r.label == label)}
            rows.append(row)
        labels = [r.label for r in results[0].runs]
        mean = {}
        for label in labels:
            mean[label] = {}
            for proto in ("posediffusion", "relpose"):
                keys = rows[0][label][proto].keys()
                mean[label][proto] = {k: _mean([r[label][proto][k] for r in rows]) for k in keys}
        summary = {"num_sequences": len(rows), "num_frames": int(num_frames), "seed": int(seed),
                   "hypotheses": int(hypotheses), "aggregate": aggregate, "steps": int(steps),
                   "solver": solver,
                   "checkpoint": str(results[0].runs[0].checkpoint), "sequences": rows,
                   "mean": mean, "time_s": time.perf_counter() - t0,
                   "written": sorted([*list_files(tmp), "summary.json"])}
        atomic_write_json(tmp / "summary.json", summary)
    summary["out"] = str(out)
    summary["results"] = results
    return summary


def _owned(out: Path) -> list[str] | None:
    """Files an earlier demo in ``out`` wrote (its ``summary.json`` manifest; a demo written
    before the manifest owns its ``summary.json`` only); None when ``out`` holds no demo."""
    if not (out / "summary.json").is_file():
        return None
    try:
        summary = read_json(out / "summary.json")
    except ValueError:
        return None
    written = summary.get("written") if isinstance(summary, dict) else None
    return [str(f) for f in written] if isinstance(written, list) else ["summary.json"]
