"""How far apart the cameras of a 10-frame draw are, and how wide the crop's field of view is:
real photo sets against the training capture types of a synthetic set.

    QUACAMFM_DATA=data/synth_deform python benchmarks/diagnostics/viewpoint_spread.py \
        ../shared/data/real/co3d_apple ../shared/data/real/fox

For each source, 200 seeded draws of 10 frames (for a synthetic category: a random training
sequence per draw, 10 of its frames; for a photo folder: 10 of its photos, the benchmark's
draws being of this kind): the pairwise relative rotation angles of the ground-truth cameras
(median and 90th percentile over all pairs of all draws, degrees), the extent of each draw
(its widest pair; 10th / 50th / 90th percentiles over the draws), and the horizontal field of
view of the centre-square crop the model sees (median, and 10th / 90th percentiles over the
draws, degrees). Nothing is trained or tuned on
the photos; this only describes them.
"""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np
import torch

from quacamfm.data.co3d import Co3dDataset
from quacamfm.data.photos import PhotoFolder
from quacamfm.evaluation.metrics import pair_indices, rotation_angle_deg

DATA = os.environ.get("QUACAMFM_DATA", "data/synth_deform")
DRAWS, FRAMES = 200, 10


def pair_angles(R: torch.Tensor) -> np.ndarray:
    """Relative rotation angles (degrees) of every unordered pair of the (N, 3, 3) rotations."""
    i, j = pair_indices(len(R))
    return rotation_angle_deg(R[j] @ R[i].transpose(-1, -2)).double().numpy()


def fov_deg(focal_px: torch.Tensor, size: float) -> float:
    return float(np.degrees(2 * np.arctan(size / 2 / float(focal_px[..., 0].median()))))


def describe(name: str, angles: list[np.ndarray], fovs: list[float]) -> dict:
    a = np.concatenate(angles)
    widest = np.array([x.max() for x in angles])  # the widest pair of each draw: its extent
    row = {"source": name, "pairs": int(a.size), "median_deg": round(float(np.median(a)), 1),
           "p90_deg": round(float(np.percentile(a, 90)), 1),
           "extent_p10_p50_p90_deg": [round(float(np.percentile(widest, q)), 1)
                                      for q in (10, 50, 90)],
           "fov_deg": round(float(np.median(fovs)), 1),
           "fov_p10_p90_deg": [round(float(np.percentile(fovs, q)), 1) for q in (10, 90)]}
    print(json.dumps(row))
    return row


def main() -> None:
    rng = np.random.default_rng(0)
    rows = []
    meta = json.load(open(f"{DATA}/synth_meta.json"))
    for cat in meta["params"]["seen_categories"]:
        ds = Co3dDataset(DATA, categories=[cat], split="train", num_frames=FRAMES,
                         image_size=160, load_images=False, min_frames=FRAMES)
        angles, fovs = [], []
        for _ in range(DRAWS):
            it = ds[int(rng.integers(len(ds)))]
            angles.append(pair_angles(it["R_cam_from_world"]))
            fovs.append(fov_deg(it["focal_px"], 160))
        rows.append(describe(f"{DATA}:{cat}", angles, fovs))
    for folder in sys.argv[1:]:
        item = PhotoFolder(folder, image_size=64, max_side=256)[0]
        R, n = item["R_cam_from_world"], len(item["frame_keys"])
        angles = []
        for _ in range(DRAWS):
            sel = torch.as_tensor(rng.choice(n, FRAMES, replace=False))
            angles.append(pair_angles(R[sel]))
        rows.append(describe(folder, angles, [fov_deg(item["focal_px"], 64)]))
    assert all(math.isfinite(r["median_deg"]) for r in rows)


if __name__ == "__main__":
    main()
