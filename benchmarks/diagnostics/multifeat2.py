import os
W = os.environ.get("QUACAMFM_DIAG_DIR", "diag")  # work folder of these scripts
os.makedirs(W, exist_ok=True)
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
import json, time, torch
import torch.nn.functional as F
from pathlib import Path
from quacamfm.data.co3d import Co3dDataset
from quacamfm.models.backbones import build_backbone
torch.set_num_threads(2)
root = Path(DATA)
meta = json.loads((root / "synth_meta.json").read_text())
seen = meta["params"]["seen_categories"]
bb = build_backbone("efficientnet_lite0", weights=None, frozen=True, grid=2, scales=(1.0,), input_size=160).eval()
m = bb.trunk.model
acts = {}
for i in (3, 4, 5):
    m.blocks[i].register_forward_hook(lambda mod, inp, out, i=i: acts.__setitem__(f"b{i}", out))
def feats(images):
    with torch.no_grad():
        x = (images - bb.mean) / bb.std
        head = m.forward_features(x)
        o = {"b4_5": F.adaptive_avg_pool2d(acts["b4"], 5).flatten(1).half(),
             "b5_4": F.adaptive_avg_pool2d(acts["b5"], 4).flatten(1).half(),
             "b3_4": F.adaptive_avg_pool2d(acts["b3"], 4).flatten(1).half()}
        ms = F.adaptive_avg_pool2d(acts["b4"], 4).flatten(1)
        for sc in (0.5, 1/3):
            sz = int(round(160 * sc))
            m.forward_features(F.interpolate(x, size=(sz, sz), mode="bilinear", align_corners=False, antialias=True))
            ms = ms + F.adaptive_avg_pool2d(acts["b4"], 4).flatten(1)
        o["b4_4ms"] = (ms / 3).half()
        return o
ds = Co3dDataset(root, categories=seen, split="train", num_frames=(3, 20), image_size=160, load_images=True, min_frames=10)
seqs = ds._seqs[::3]
out = []; t0 = time.time()
for seq in seqs:
    ks = list(range(len(seq)))
    ims, R, t, f, p = ds._load_frames(seq, ks, None)
    out.append({"cat": seq.category, "R": R.float(), "t": t.float(), **{"f_" + k: v for k, v in feats(ims).items()}})
print("train", len(out), time.time() - t0, flush=True)
torch.save(out, f"{W}/mf2_train.pt")
dt = Co3dDataset(root, categories=seen, split="test", num_frames=10, image_size=160, load_images=True, min_frames=10)
out = []
for i in range(len(dt)):
    it = dt[i]
    out.append({"cat": it["category"], "R": it["R_cam_from_world"], "t": it["t_cam_from_world"], **{"f_" + k: v for k, v in feats(it["images"]).items()}})
torch.save(out, f"{W}/mf2_test_seen.pt"); print("test", time.time() - t0)
