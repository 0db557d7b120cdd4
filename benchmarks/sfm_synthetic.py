"""The geometry pipeline (quacamfm.sfm) on rendered sequences with known cameras: a validation
set for its settings that is not the real photos.

The real apple and fox photos are a check, not a tuning set, so the pipeline's choices are
compared here first: sequences of a synthetic CO3D-layout set rendered at photo-like resolution
(``--make`` renders one: version 2.0 generator, object orbits, rooms and the held-out style,
640 x 480, random focal lengths, its own seed), random subsets of N frames, 5 draws per sequence
with fixed seeds, the focal length unknown to the pipeline (as with photos without EXIF), no
prior (a camera the pipeline does not pose counts as a failure). Scored with the PoseDiffusion
protocol like ``real_photos_sfm.py``.

    PYTHONPATH=src python benchmarks/sfm_synthetic.py --make out/sfm_val_data
    OMP_WAIT_POLICY=PASSIVE PYTHONPATH=src python benchmarks/sfm_synthetic.py \
        --root out/sfm_val_data --out docs/sfm_synthetic --sizes 3 --draws 3

Variants: ``<matcher>`` (the defaults), with ``-cycles`` (``SfmOptions(calibrate_by_cycles=
True)``: triplet-cycle self-calibration where the inlier counts do not decide) and / or
``-refit`` (``refit_uncalibrated=True``: poses of ``UNCALIBRATED`` pairs re-estimated with trusted
intrinsics) and / or ``-gt`` (the true intrinsics given, as a user with calibrated cameras
would).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from real_photos_sfm import score  # noqa: E402  (same scoring as the real-photo table)

from quacamfm.io.co3d import load_frame_annotations, read_co3d_sequence  # noqa: E402
from quacamfm.matching import build_matcher, select_pairs  # noqa: E402
from quacamfm.sfm import SfmOptions, reconstruct  # noqa: E402
from quacamfm.utils import atomic_write_json, atomic_write_text  # noqa: E402

#: the validation set: frozen here so that it is re-made identically
MAKE = {"preset": "proc", "seed": 7, "image_hw": (480, 640),
        "image_hw_choices": ((480, 640), (640, 480)),
        "categories": ["proc_object", "proc_room", "heldout_object"], "num_sequences": 8,
        "num_frames": 12}


def make(root: str) -> None:
    from quacamfm.data.synthetic.generate import generate_dataset
    from quacamfm.data.synthetic.presets import get_preset

    kw = dict(MAKE)
    preset, seed = kw.pop("preset"), kw.pop("seed")
    generate_dataset(root, get_preset(preset, **kw), seed=seed, workers=1)


def sequences(root: Path) -> list[dict[str, Any]]:
    """Every sequence of every category under ``root``: image paths and OpenCV cameras."""
    out = []
    for ann in sorted(root.glob("*/frame_annotations.jgz")):
        frames = load_frame_annotations(ann)
        names = sorted({str(f["sequence_name"]) for f in frames})
        for name in names:
            cams = read_co3d_sequence(ann, name)
            paths = [str(ann.parent / name / "images" / n) for n in cams.names]
            out.append({"category": ann.parent.name, "name": name, "paths": paths,
                        "R": cams.cameras.R_cam_from_world.numpy(),
                        "t": cams.cameras.t_cam_from_world.numpy(),
                        "focal": cams.cameras.focal_px.numpy(),
                        "principal": cams.cameras.principal_px.numpy()})
    return out


def draw(seq: dict[str, Any], n: int, d: int) -> list[int]:
    rng = np.random.default_rng([zlib.crc32(seq["name"].encode()), n, d])
    return sorted(rng.choice(len(seq["paths"]), size=n, replace=False).tolist())


_FEATS: dict[tuple[str, str], Any] = {}
_MATCHERS: dict[str, Any] = {}


def run(variant: str, seq: dict[str, Any], idx: list[int]) -> dict[str, Any]:
    matcher, *flags = variant.split("-")
    bad = set(flags) - {"cycles", "refit", "gt"}
    if bad:
        raise ValueError(f"unknown variant flags {sorted(bad)} in {variant!r}")
    opts = SfmOptions(calibrate_by_cycles="cycles" in flags, refit_uncalibrated="refit" in flags)
    if matcher not in _MATCHERS:  # built once: networks load their weights
        _MATCHERS[matcher] = build_matcher(matcher)
    m = _MATCHERS[matcher]
    paths = [seq["paths"][k] for k in idx]
    t0 = time.process_time()
    feats = []
    for p in paths:
        if (matcher, p) not in _FEATS:
            _FEATS[(matcher, p)] = m.extract(p)
        feats.append(_FEATS[(matcher, p)])
    matches = m.match_pairs(feats, select_pairs(feats, None, opts.exhaustive_max,
                                                opts.neighbours, opts.prior_neighbours))
    intrinsics = (seq["focal"][idx], seq["principal"][idx]) if "gt" in flags else None
    res = reconstruct(paths, features=feats, matches=matches, options=opts,
                      intrinsics=intrinsics)
    sub = {"paths": paths}
    gt = {"R_cam_from_world": seq["R"][idx], "t_cam_from_world": seq["t"][idx]}
    met = score_gt(sub, gt, res.R_cam_from_world, res.t_cam_from_world, res.valid)
    fe = res.info.get("focal_estimate") or {}
    met.update(cpu_s=time.process_time() - t0, focal_method=fe.get("method"))
    return met


def score_gt(sub, gt, R, t, valid) -> dict[str, float]:
    import torch

    item = {"paths": sub["paths"],
            "R_cam_from_world": torch.as_tensor(gt["R_cam_from_world"]),
            "t_cam_from_world": torch.as_tensor(gt["t_cam_from_world"])}
    return score(item, R, t, valid)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--make", metavar="ROOT", help="render the validation set into ROOT")
    ap.add_argument("--root", help="validation set (CO3D layout)")
    ap.add_argument("--out", help="results OUT.json / OUT.md")
    ap.add_argument("--sizes", default="3,5")
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--variants", default="xfeat,xfeat-cycles-refit,sift,sift-cycles-refit,"
                    "xfeat-gt,xfeat-gt-refit,sift-gt,sift-gt-refit")
    a = ap.parse_args(argv)
    if a.make:
        make(a.make)
        return 0
    if not (a.root and a.out):
        ap.error("--root and --out are needed (or --make ROOT)")
    seqs = sequences(Path(a.root))
    sizes = [int(s) for s in a.sizes.split(",")]
    variants = a.variants.split(",")
    out_json = Path(a.out + ".json")
    results = json.loads(out_json.read_text()) if out_json.is_file() else {}
    for n in sizes:
        for seq in seqs:
            for d in range(a.draws):
                idx = draw(seq, n, d)
                for v in variants:
                    key = f"{n}/{seq['category']}/{seq['name']}/{d}/{v}"
                    if key in results:
                        continue
                    results[key] = run(v, seq, idx)
                    atomic_write_json(out_json, results)
                print(n, seq["name"], d, {v: round(results[f"{n}/{seq['category']}/"
                                                          f"{seq['name']}/{d}/{v}"]["RRA@15"], 1)
                                          for v in variants}, flush=True)
    lines = [f"# quacamfm.sfm on rendered sequences ({len(seqs)} sequences of the validation "
             f"set, `--make`: {MAKE}; {a.draws} draws each; no prior; the focal length unknown "
             "except in the `-gt` variants)", "",
             f"Command: `python benchmarks/sfm_synthetic.py --root ROOT --out OUT --sizes "
             f"{a.sizes} --draws {a.draws} --variants {a.variants}`", "",
             "| N | variant | runs | posed % | RRA@15 | RTA@15 | AUC@30 | cycles decided | CPU s |",
             "|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    for n in sizes:
        for v in variants:
            rows = [r for k, r in results.items() if k.startswith(f"{n}/") and k.endswith(f"/{v}")]
            if not rows:
                continue
            mean = {k: float(np.mean([r[k] for r in rows]))
                    for k in ("registered", "RRA@15", "RTA@15", "AUC@30", "cpu_s")}
            cyc = sum(r.get("focal_method") == "cycles" for r in rows)
            lines.append(f"| {n} | {v} | {len(rows)} | {mean['registered']:.0f} | "
                         f"{mean['RRA@15']:.1f} | {mean['RTA@15']:.1f} | {mean['AUC@30']:.1f} | "
                         f"{cyc} | {mean['cpu_s']:.1f} |")
    atomic_write_text(Path(a.out + ".md"), "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
