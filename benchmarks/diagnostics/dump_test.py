"""The backbone features of the protocol test items at 10 frames -> test_{seen,unseen}.pt."""
import time, torch
from quacamfm.data.co3d import Co3dDataset
from _common import W, ROOT, categories, lite0_with_hooks
torch.set_num_threads(2)
bb, _, _ = lite0_with_hooks((), scales=(1.0, 0.5, 1/3))
for name in ("seen", "unseen"):
    cats = categories(name)
    ds = Co3dDataset(ROOT, categories=cats, split="test", num_frames=10, image_size=160, load_images=True, min_frames=10)
    out = []; t0 = time.time()
    for i in range(len(ds)):
        it = ds[i]
        with torch.no_grad():
            f = bb(it["images"])
        out.append({"cat": it["category"], "R": it["R_cam_from_world"], "t": it["t_cam_from_world"], "feats": f.half(), "keys": it["frame_keys"]})
    print(name, len(out), time.time() - t0, flush=True)
    torch.save(out, f"{W}/test_{name}.pt")
