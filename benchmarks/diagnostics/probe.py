import os
W = os.environ.get("QUACAMFM_DIAG_DIR", "diag")  # work folder of these scripts
os.makedirs(W, exist_ok=True)
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
import torch, time, sys
from torch import nn
from quacamfm.geometry.canonical import canonicalize
torch.set_num_threads(1); torch.manual_seed(0)
sl = slice(*[int(x) for x in sys.argv[1].split(":")]) if len(sys.argv) > 1 and sys.argv[1] else slice(None)
steps = int(sys.argv[2]) if len(sys.argv) > 2 else 3000
key = sys.argv[3] if len(sys.argv) > 3 else "feats"
train = torch.load(sys.argv[4] if len(sys.argv) > 4 else f"{W}/train.pt"); test = torch.load(sys.argv[5] if len(sys.argv) > 5 else f"{W}/test_seen.pt")
for it in train + test: it["feats"] = it[key]
F = torch.stack([it["feats"][:, sl] for it in train if it["feats"].shape[0] == 50]).float()  # S,50,D
R = torch.stack([it["R"] for it in train if it["R"].shape[0] == 50])
S, _, D = F.shape; print(S, D)
mu, sd = F.mean((0, 1)), F.std((0, 1)) + 1e-3
def rel(Ra, Rb): return Rb @ Ra.transpose(-1, -2)  # cam_b from cam_a
def sixd(x):
    a, b = x[..., :3], x[..., 3:]
    a = nn.functional.normalize(a, dim=-1); b = nn.functional.normalize(b - (a * b).sum(-1, keepdim=True) * a, dim=-1)
    return torch.stack([a, b, torch.cross(a, b, dim=-1)], -2)
net = nn.Sequential(nn.Linear(2 * D, 512), nn.GELU(), nn.Linear(512, 512), nn.GELU(), nn.Linear(512, 6))
opt = torch.optim.AdamW(net.parameters(), 1e-3, weight_decay=0.01)
g = torch.Generator().manual_seed(0)
def ang(Rp, Rg):
    c = ((Rp @ Rg.transpose(-1, -2)).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    return torch.rad2deg(torch.acos(c.clamp(-1, 1)))
t0 = time.time()
for step in range(steps):
    s = torch.randint(0, S, (256,), generator=g); i = torch.randint(0, 50, (256,), generator=g); j = torch.randint(0, 50, (256,), generator=g)
    x = torch.cat([(F[s, i] - mu) / sd, (F[s, j] - mu) / sd], -1)
    Rg = rel(R[s, i], R[s, j])
    Rp = sixd(net(x))
    loss = (Rp - Rg).abs().mean()
    opt.zero_grad(); loss.backward(); opt.step()
    if step % 1000 == 0: print(step, float(loss), float(ang(Rp, Rg).median()), f"{time.time()-t0:.0f}s", flush=True)
with torch.no_grad():
    errs = []
    for it in test:
        f = (it["feats"][:, sl].float() - mu) / sd
        ii, jj = torch.triu_indices(10, 10, 1)
        Rp = sixd(net(torch.cat([f[ii], f[jj]], -1)))
        errs.append(ang(Rp, rel(it["R"][ii], it["R"][jj])))
    e = torch.cat(errs); print("TEST pair RRA15", float((e < 15).float().mean() * 100), "median", float(e.median()))
    s = torch.arange(0, 200); i = torch.randint(0, 50, (200,), generator=g); j = torch.randint(0, 50, (200,), generator=g)
    e = ang(sixd(net(torch.cat([(F[s, i] - mu) / sd, (F[s, j] - mu) / sd], -1))), rel(R[s, i], R[s, j]))
    print("TRAIN pair RRA15", float((e < 15).float().mean() * 100), "median", float(e.median()))
