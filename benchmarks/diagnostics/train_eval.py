"""Accuracy of a trained run on 200 TRAIN sequences (10 frames each), from cached features.

python train_eval.py RUN_DIR FEATURE_CACHE_DIR"""
import os, sys, json, torch, numpy as np
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
from collections import defaultdict
from quacamfm.training.checkpoint import load_checkpoint
from quacamfm.models.feature_cache import FeatureCache
from quacamfm.data.co3d import Co3dDataset
from quacamfm.geometry.canonical import canonicalize
from quacamfm.evaluation.metrics import pairwise_errors, accuracy, auc
torch.set_num_threads(1)
run, cache = sys.argv[1], sys.argv[2]
model, cfg = load_checkpoint(run, build_backbone=False)
fc = FeatureCache.open(cache)
meta = json.load(open(f"{DATA}/synth_meta.json"))
ds = Co3dDataset(DATA, categories=meta["params"]["seen_categories"], split="train", num_frames=10, image_size=160, load_images=False, min_frames=10)
rng = np.random.default_rng(0)
sel = rng.choice(len(ds), 200, replace=False)
g = torch.Generator().manual_seed(0)
by = defaultdict(lambda: ([], []))
for i in sel:
    it = ds[int(i)]
    f = model.batch_features({"features": fc.get(it["frame_keys"])[None],
                              "focal_px": it["focal_px"][None], "image_hw": it["image_hw"][None]})
    with torch.no_grad():
        out = model.sample(f, 1, g, steps=30)
    r, t = pairwise_errors(out.R_cam_from_world[0, 0], out.t_cam_from_world[0, 0], it["R_cam_from_world"], it["t_cam_from_world"])
    by[it["category"]][0].append(r); by[it["category"]][1].append(t)
res = defaultdict(list)
for c, (r, t) in by.items():
    r = torch.cat(r); t = torch.cat(t)
    res["rra15"].append(accuracy(r, 15)); res["rta15"].append(accuracy(t, 15)); res["auc30"].append(auc(r, t))
print(run, {k: round(float(np.mean(v)), 1) for k, v in res.items()})
