import os
W = os.environ.get("QUACAMFM_DIAG_DIR", "diag")  # work folder of these scripts
os.makedirs(W, exist_ok=True)
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
import json, time, torch
from pathlib import Path
from quacamfm.data.co3d import Co3dDataset
from quacamfm.models.backbones import build_backbone
torch.set_num_threads(2)
root = Path(DATA)
meta = json.loads((root / "synth_meta.json").read_text())
bb = build_backbone("efficientnet_lite0", weights=None, frozen=True, grid=2, scales=(1.0, 0.5, 1/3), input_size=160).eval()
for name in ("seen", "unseen"):
    cats = meta["params"][f"{name}_categories"]
    ds = Co3dDataset(root, categories=cats, split="test", num_frames=10, image_size=160, load_images=True, min_frames=10)
    out = []; t0 = time.time()
    for i in range(len(ds)):
        it = ds[i]
        with torch.no_grad():
            f = bb(it["images"])
        out.append({"cat": it["category"], "R": it["R_cam_from_world"], "t": it["t_cam_from_world"], "feats": f.half(), "keys": it["frame_keys"]})
    print(name, len(out), time.time() - t0, flush=True)
    torch.save(out, f"{W}/test_{name}.pt")
