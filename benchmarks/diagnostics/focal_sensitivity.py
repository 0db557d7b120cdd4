"""How much a focal-conditioned run's predictions depend on the focal length it is given.

    OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/diagnostics/focal_sensitivity.py RUN \
        SPEC [--items 30] [--frames 10] [--scales 0.5,2]

For the first ``--items`` protocol test items of ``SPEC`` (a dataset spec of ``quacamfm eval``,
e.g. ``synthetic:data/synth_proc:unseen``), the first hypothesis (30 Euler steps, sampling seed
= the item's index) with the item's own focal lengths and with them scaled by each of
``--scales``, the same images and prior draw: RRA@15 with each, and the median angle between
the relative rotations predicted with the true and with the scaled focal lengths (0 if the
model ignored its focal input). Real photo folders are one item per ``--seed``; use
``--seeds 0-19`` for those.
"""
import argparse

import numpy as np
import torch

from quacamfm.data.datasets import build_dataset
from quacamfm.evaluation.metrics import accuracy, pairwise_errors
from quacamfm.methods import build_predictor


def protocol_items(spec: str, frames: int, image_size: int, count: int, seeds: str) -> list:
    """The first ``count`` protocol test items of ``spec`` over the dataset seeds ``seeds``
    (``"0"`` or a range ``"0-19"``; a photo folder is one item per seed)."""
    lo, _, hi = seeds.partition("-")
    items = []
    for seed in range(int(lo), int(hi or lo) + 1):
        ds = build_dataset(spec, "test", frames, image_size=image_size, seed=seed)
        items += [ds[k] for k in range(min(len(ds), count - len(items)))]
        if len(items) >= count:
            break
    return items


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("spec")
    ap.add_argument("--items", type=int, default=30)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--scales", default="0.5,2")
    ap.add_argument("--seeds", default="0", help="dataset seeds, e.g. 0-19 for photo folders")
    a = ap.parse_args()
    torch.set_num_threads(1)
    pred = build_predictor(f"quacamfm:{a.run}", steps=30)
    if not getattr(pred.model, "focal_input", False):
        raise SystemExit(f"{a.run} is not focal-conditioned (model.focal_input is false)")
    scales = [float(s) for s in a.scales.split(",")]
    items = protocol_items(a.spec, a.frames, pred.image_size, a.items, a.seeds)
    rot = {1.0: []} | {s: [] for s in scales}
    change = {s: [] for s in scales}
    for k, item in enumerate(items):
        out = {}
        for s in rot:
            it = dict(item) | {"focal_px": item["focal_px"] * s}
            p = pred.predict(it, 1, torch.Generator().manual_seed(k))
            out[s] = (p.R_cam_from_world[0], p.t_cam_from_world[0])
            r, _ = pairwise_errors(p.R_cam_from_world[0], p.t_cam_from_world[0],
                                   item["R_cam_from_world"], item["t_cam_from_world"])
            rot[s].append(r)
        for s in scales:
            # the scaled focal's relative rotations scored against the true focal's
            change[s].append(pairwise_errors(*out[s], *out[1.0])[0])
    print(f"{a.run} on {a.spec}, {len(items)} items of {a.frames} frames")
    for s in rot:
        line = f"focal x {s:g}: RRA@15 {accuracy(torch.cat(rot[s]), 15):.1f}"
        if s in change:
            line += (f", relative rotations moved by median "
                     f"{np.median(torch.cat(change[s]).numpy()):.2f} deg from the true focal's")
        print(line)


if __name__ == "__main__":
    main()
