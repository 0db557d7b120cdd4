"""First hypothesis, medoid and three means of K hypotheses on the seen test items (fifth round).

``python consensus_variants.py RUN SPLIT K MAX_SEQUENCES`` (MAX_SEQUENCES 0: all items): a
trained QuacamFM run on ``synthetic:$QUACAMFM_DATA:SPLIT`` at 10 frames, seed 0, 30 Euler
steps, the harness' per-item seeds. Variants: ``first``, ``medoid`` (the library's),
``mean_all`` / ``mean_trim2`` / ``mean_trim1.5`` (every hypothesis aligned onto the medoid --
world rotation from the rotations, then a similarity on the camera centres, fitted separately
with Umeyama -- and averaged; trimmed: only hypotheses within 2 / 1.5 x the median distance to
the medoid). The library's :func:`quacamfm.inference.consensus.consensus_pose` is the 1.5 rule
with the centres' scale and offset fitted given the world rotation (one alignment for both).
"""
import sys
import time

import roma
import torch

from quacamfm.inference.uncertainty import _rel_angle, hypothesis_uncertainty, relative_rotations
from quacamfm.data.datasets import build_dataset, items_per_category
from quacamfm.evaluation.metrics import umeyama
from quacamfm.methods import build_predictor

from quacamfm.evaluation.protocols import aggregate, evaluate_sample
from quacamfm.evaluation.runner import sample_seed
from quacamfm.geometry.alignment import umeyama

from _common import DATA


def mean_of(R, t, ref, trim=None):
    K, N = R.shape[:2]
    W = roma.special_procrustes((R.transpose(-1, -2) @ R[ref][None]).sum(1))
    Ra = R @ W[:, None]
    C = -(R.transpose(-1, -2) @ t[..., None])[..., 0]
    Ca = []
    for k in range(K):
        s, Rw, tw = umeyama(C[k], C[ref])
        Ca.append(s * C[k] @ Rw.T + tw)
    Ca = torch.stack(Ca)
    keep = torch.ones(K, dtype=torch.bool)
    if trim is not None:
        rel = relative_rotations(R)
        iu = torch.triu_indices(N, N, 1)
        d = _rel_angle(rel, rel[ref][None].expand_as(rel))[:, iu[0], iu[1]].mean(-1)
        if (d > 0).any():
            keep = d <= trim * d[d > 0].median()
        keep[ref] = True
    Rm = roma.special_procrustes(Ra[keep].mean(0))
    Cm = Ca[keep].mean(0)
    return Rm, -(Rm @ Cm[..., None])[..., 0]


run, split, K, maxseq = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
pred = build_predictor(f"quacamfm:{run}", steps=30)
ds = build_dataset(f"synthetic:{DATA}:{split}", "test", 10, image_size=pred.image_size or 224,
                   load_images=pred.needs_images, seed=0)
idx = items_per_category(ds, maxseq if maxseq > 0 else None)
names = ["first", "medoid", "mean_all", "mean_trim2", "mean_trim1.5"]
recs = {n: [] for n in names}
t0 = time.time()
for i in idx:
    item = ds[i]
    Rg = torch.as_tensor(item["R_cam_from_world"], dtype=torch.float64)
    tg = torch.as_tensor(item["t_cam_from_world"], dtype=torch.float64)
    g = torch.Generator().manual_seed(sample_seed(0, 10, i))
    p = pred.predict(item, K, g)
    R, t = p.R_cam_from_world.double(), p.t_cam_from_world.double()
    m, _ = hypothesis_uncertainty(R, None)
    outs = {"first": (R[0], t[0]), "medoid": (R[m], t[m]), "mean_all": mean_of(R, t, m),
            "mean_trim2": mean_of(R, t, m, 2.0), "mean_trim1.5": mean_of(R, t, m, 1.5)}
    cat = str(item.get("category"))
    for n, (Rp, tp) in outs.items():
        recs[n].append(evaluate_sample("posediffusion", (Rp, tp), (Rg, tg), category=cat))
print(f"{len(idx)} items, K={K}, {time.time() - t0:.0f}s")
for n in names:
    a = aggregate("posediffusion", recs[n])["mean"]
    print(n, {k: round(a[k], 1) for k in ("RRA@15", "RTA@15", "AUC@30", "RRA@5")})
