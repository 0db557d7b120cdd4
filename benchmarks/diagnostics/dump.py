"""Dump cached train features + all-frame poses, and encoded test items, for fast experiments."""
import os
W = os.environ.get("QUACAMFM_DIAG_DIR", "diag")  # work folder of these scripts
os.makedirs(W, exist_ok=True)
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
import json, sys, time, torch, numpy as np
from pathlib import Path
from quacamfm.data.co3d import Co3dDataset
from quacamfm.models.feature_cache import FeatureCache
from quacamfm.models.backbones import build_backbone
root = Path(DATA)
meta = json.loads((root / "synth_meta.json").read_text())
seen = meta["params"]["seen_categories"]; unseen = meta["params"]["unseen_categories"]
cache = FeatureCache.open(os.environ.get("QUACAMFM_CACHE", "data/feature_cache_cpu"))
print(cache.meta)
ds = Co3dDataset(root, categories=seen, split="train", num_frames=(3, 20), image_size=160,
                 load_images=False, min_frames=10)
out = []
t0 = time.time()
for seq in ds._seqs:
    ks = list(range(len(seq)))
    _, R, t, f, p = ds._load_frames(seq, ks, None)
    keys = [ds._frame_key(seq, k) for k in ks]
    out.append({"cat": seq.category, "name": seq.name, "R": R.float(), "t": t.float(),
                "feats": cache.get(keys).half()})
print(len(out), "train seqs", time.time() - t0)
torch.save(out, f"{W}/train.pt")
