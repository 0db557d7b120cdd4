"""Single-scale (and one 3-scale) features of several EfficientNet-Lite0 maps for every third seen
train sequence and the seen test items at 10 frames.

python multifeat.py 1   -> mf_train.pt, mf_test_seen.pt   (head 2x2, blocks[6]/[4]/[2] 4x4)
python multifeat.py 2   -> mf2_train.pt, mf2_test_seen.pt (blocks[4] 5x5, [5]/[3] 4x4, [4] 4x4 3 scales)
"""
import sys, time, torch
import torch.nn.functional as F
from quacamfm.data.co3d import Co3dDataset
from _common import W, ROOT, categories, lite0_with_hooks
torch.set_num_threads(2)
ROUND = sys.argv[1] if len(sys.argv) > 1 else "1"
if ROUND not in ("1", "2"):
    sys.exit(f"round must be 1 or 2, got {ROUND!r}")
seen = categories("seen")
bb, m, acts = lite0_with_hooks((2, 4, 6) if ROUND == "1" else (3, 4, 5))
def pool(a, g):
    return F.adaptive_avg_pool2d(a, g).flatten(1)
def feats(images):
    with torch.no_grad():
        x = (images - bb.mean) / bb.std
        head = m.forward_features(x)
        if ROUND == "1":
            return {"head2": pool(head, 2).half(), "b6_4": pool(acts["b6"], 4).half(),
                    "b4_4": pool(acts["b4"], 4).half(), "b2_4": pool(acts["b2"], 4).half()}
        o = {"b4_5": pool(acts["b4"], 5).half(), "b5_4": pool(acts["b5"], 4).half(),
             "b3_4": pool(acts["b3"], 4).half()}
        ms = pool(acts["b4"], 4)
        for sc in (0.5, 1/3):
            sz = int(round(160 * sc))
            m.forward_features(F.interpolate(x, size=(sz, sz), mode="bilinear", align_corners=False, antialias=True))
            ms = ms + pool(acts["b4"], 4)
        o["b4_4ms"] = (ms / 3).half()
        return o
prefix = "mf" if ROUND == "1" else "mf2"
ds = Co3dDataset(ROOT, categories=seen, split="train", num_frames=(3, 20), image_size=160, load_images=True, min_frames=10)
out = []; t0 = time.time()
for seq in ds._seqs[::3]:
    ims, R, t, f, p = ds._load_frames(seq, list(range(len(seq))), None)
    out.append({"cat": seq.category, "R": R.float(), "t": t.float(), **{"f_" + k: v for k, v in feats(ims).items()}})
print("train", len(out), time.time() - t0, flush=True)
torch.save(out, f"{W}/{prefix}_train.pt")
dt = Co3dDataset(ROOT, categories=seen, split="test", num_frames=10, image_size=160, load_images=True, min_frames=10)
out = []
for i in range(len(dt)):
    it = dt[i]
    out.append({"cat": it["category"], "R": it["R_cam_from_world"], "t": it["t_cam_from_world"], **{"f_" + k: v for k, v in feats(it["images"]).items()}})
torch.save(out, f"{W}/{prefix}_test_seen.pt"); print("test", time.time() - t0)
