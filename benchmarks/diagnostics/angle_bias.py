"""Where a model's relative rotations go wrong: their size or their axis.

    OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/diagnostics/angle_bias.py METHOD SPEC \
        [--items 30] [--frames 10] [--seeds 0-19]

``METHOD`` is a method spec of ``quacamfm eval`` (``quacamfm:RUN``, ``static``, ...), ``SPEC``
a dataset spec (``synthetic:data/synth_proc:unseen``, ``photos:FOLDER``; photo folders are one
item per ``--seeds`` draw; the first items of a synthetic split are its first categories). For
the first hypothesis (the method's default steps, sampling seed
= the item's index) of each of the first ``--items`` protocol items, over all camera pairs
(``i < j``): the true and predicted relative rotation angles (median, degrees), their ratio,
their Spearman rank correlation; RRA@15 pooled over the pairs (not the tables'
per-category mean); the share of pairs whose predicted angle is within
15 degrees of the true one ("size right"), and among those the share also within 15 degrees
overall ("axis right too"). A model that only gets the size wrong has a low first share and a
high second one. Describes; nothing is tuned on it.
"""
import argparse

import numpy as np
import torch
from scipy.stats import spearmanr

from focal_sensitivity import protocol_items

from quacamfm.evaluation.metrics import (
    pair_indices,
    pairwise_errors,
    relative_poses,
    rotation_angle_deg,
)
from quacamfm.methods import build_predictor


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("method")
    ap.add_argument("spec")
    ap.add_argument("--items", type=int, default=30)
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--seeds", default="0", help="dataset seeds, e.g. 0-19 for photo folders")
    a = ap.parse_args()
    torch.set_num_threads(1)
    pred = build_predictor(a.method)
    size = getattr(pred, "image_size", None) or 224  # reference methods read no pixels
    items = protocol_items(a.spec, a.frames, size, a.items, a.seeds)
    true_ang, pred_ang, err, missing = [], [], [], []
    for k, item in enumerate(items):
        p = pred.predict(item, 1, torch.Generator().manual_seed(k))
        Rp, tp = p.R_cam_from_world[0].double(), p.t_cam_from_world[0].double()
        Rg = torch.as_tensor(item["R_cam_from_world"], dtype=torch.float64)
        tg = torch.as_tensor(item["t_cam_from_world"], dtype=torch.float64)
        i, j = pair_indices(len(Rg))
        ok = p.valid[0][i] & p.valid[0][j]  # pairs with a missing camera are left out (counted)
        true_ang.append(rotation_angle_deg(relative_poses(Rg, tg, i, j)[0])[ok])
        pred_ang.append(rotation_angle_deg(relative_poses(Rp, tp, i, j)[0])[ok])
        err.append(pairwise_errors(Rp, tp, Rg, tg)[0][ok])
        missing.append(int((~ok).sum()))
    g, q, e = (torch.cat(x).numpy() for x in (true_ang, pred_ang, err))
    size_ok = np.abs(q - g) < 15
    # Spearman is undefined for a constant prediction (static)
    rho = spearmanr(g, q).statistic if np.ptp(q) > 1e-6 else float("nan")
    print(f"{a.method} on {a.spec}: {len(items)} items of {a.frames} frames, {len(g)} pairs")
    print(f"  median angle: true {np.median(g):.1f}, predicted {np.median(q):.1f} "
          f"(ratio {np.median(q) / max(np.median(g), 1e-9):.2f}); Spearman {rho:.2f}")
    if sum(missing):
        print(f"  {sum(missing)} pairs with a missing camera left out of what follows")
    print(f"  RRA@15 (pooled over pairs) {100 * np.mean(e < 15):.1f}; "
          f"size right {100 * size_ok.mean():.1f}; "
          f"axis right too {100 * np.mean(e[size_ok] < 15) if size_ok.any() else 0:.1f}")


if __name__ == "__main__":
    main()
