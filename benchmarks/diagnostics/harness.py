import os
W = os.environ.get("QUACAMFM_DIAG_DIR", "diag")  # work folder of these scripts
os.makedirs(W, exist_ok=True)
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
import argparse, json, math, time, copy, torch
from collections import defaultdict
from quacamfm.configs.model import ModelConfig
from quacamfm.models.pose_flow import PoseFlowModel
from quacamfm.geometry.canonical import canonicalize
from quacamfm.evaluation.metrics import pairwise_errors, accuracy, auc

p = argparse.ArgumentParser()
p.add_argument("--steps", type=int, default=3000)
p.add_argument("--bs", type=int, default=8)
p.add_argument("--nmin", type=int, default=3); p.add_argument("--nmax", type=int, default=20)
p.add_argument("--ipb", type=int, default=0, help="images per batch budget (0: use bs)")
p.add_argument("--lr", type=float, default=3e-4)
p.add_argument("--warmup", type=int, default=300)
p.add_argument("--ema", type=float, default=0.0)
p.add_argument("--set", action="append", default=[])
p.add_argument("--threads", type=int, default=1)
p.add_argument("--nseq", type=int, default=0, help="restrict to first n train seqs")
p.add_argument("--eval_every", type=int, default=0)
p.add_argument("--tag", default="x")
p.add_argument("--feat_slice", default="", help="e.g. 0:1280")
p.add_argument("--wd", type=float, default=0.01)
p.add_argument("--train_file", default=f"{W}/train.pt")
p.add_argument("--test_prefix", default=f"{W}/test_")
p.add_argument("--feat", default="feats")
p.add_argument("--no_unseen", action="store_true")
p.add_argument("--refcat", action="store_true")
p.add_argument("--stdz", action="store_true")
p.add_argument("--whiten", type=int, default=0)
p.add_argument("--corr", type=int, default=0, help="cells per frame for ref correlation")
p.add_argument("--corr_all", action="store_true")
a = p.parse_args()
torch.set_num_threads(a.threads)
torch.manual_seed(0)
cfgd = {}
for s in a.set:
    k, v = s.split("="); cfgd[k] = json.loads(v)
cfg = ModelConfig(**cfgd)
train = torch.load(a.train_file)
for it in train: it["feats"] = it[a.feat]
if a.nseq: train = train[: a.nseq]
tests = {k: torch.load(f"{a.test_prefix}{k}.pt") for k in (("seen",) if a.no_unseen else ("seen", "unseen"))}
for v in tests.values():
    for it in v: it["feats"] = it[a.feat]
if a.stdz:
    allf = torch.cat([it["feats"].float() for it in train])
    mu, sd = allf.mean(0), allf.std(0) + 1e-3
    for it in train + [x for v in tests.values() for x in v]:
        it["feats"] = ((it["feats"].float() - mu) / sd).half()
    if a.whiten:
        z = ((allf - mu) / sd)
        cov = z.T @ z / len(z)
        ev, U = torch.linalg.eigh(cov.double())
        ev, U = ev.flip(0)[: a.whiten].float(), U.flip(1)[:, : a.whiten].float()
        W = U / (ev + 1e-2).sqrt()
        print("whiten", a.whiten, "kept var", float(ev.sum() / torch.trace(cov)), flush=True)
        for it in train + [x for v in tests.values() for x in v]:
            it["feats"] = (it["feats"].float() @ W).half()
        del z
    del allf
sl = slice(*[int(x) for x in a.feat_slice.split(":")]) if a.feat_slice else slice(None)
D = train[0]["feats"][:, sl].shape[-1] * (2 if a.refcat else 1) + a.corr ** 2
def rc(f):
    if a.corr:
        B, N, Dd = f.shape
        z = f.reshape(B, N, -1, a.corr)
        z = z / (z.norm(dim=2, keepdim=True) + 1e-3)
        c = torch.einsum("bnca,bcd->bnad", z, z[:, 0]).reshape(B, N, -1)
        f = torch.cat([f, c * 4], -1)
    return torch.cat([f, f[..., :1, :].expand_as(f)], -1) if a.refcat else f
model = PoseFlowModel(cfg, build_backbone=False, feat_dim=D)
print("params", sum(p.numel() for p in model.parameters()) / 1e6, "M", flush=True)
decay = [p for n, p in model.named_parameters() if p.ndim >= 2]
nod = [p for n, p in model.named_parameters() if p.ndim < 2]
opt = torch.optim.AdamW([{"params": decay, "weight_decay": a.wd}, {"params": nod, "weight_decay": 0}], lr=a.lr)
sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1, (s + 1) / a.warmup) * 0.5 * (1 + math.cos(math.pi * min(s, a.steps) / a.steps)))
ema = copy.deepcopy(model) if a.ema else None
g = torch.Generator().manual_seed(0)

def batch(items, n, gen):
    F, R, T = [], [], []
    for it in items:
        idx = torch.randperm(it["R"].shape[0], generator=gen)[:n]
        F.append(it["feats"][idx][:, sl].float()); R.append(it["R"][idx]); T.append(it["t"][idx])
    R = torch.stack(R).double(); T = torch.stack(T).double()
    Rc, tc, _ = canonicalize(R, T)
    return {"features": rc(torch.stack(F)), "R_cam_from_world": Rc.float(), "t_cam_from_world": tc.float()}

@torch.no_grad()
def evaluate(m, items, name, K=1):
    m.eval(); gen = torch.Generator().manual_seed(123)
    bycat = defaultdict(lambda: ([], []))
    for i in range(0, len(items), 32):
        chunk = items[i:i + 32]
        f = rc(torch.stack([it["feats"][:, sl].float() for it in chunk]))
        out = m.sample(f, 1, gen, steps=30)
        for j, it in enumerate(chunk):
            r, t = pairwise_errors(out.R_cam_from_world[j, 0], out.t_cam_from_world[j, 0], it["R"], it["t"])
            bycat[it["cat"]][0].append(r); bycat[it["cat"]][1].append(t)
    res = defaultdict(list)
    for c, (r, t) in bycat.items():
        r = torch.cat(r); t = torch.cat(t)
        res["rra15"].append(accuracy(r, 15)); res["rta15"].append(accuracy(t, 15)); res["auc30"].append(auc(r, t))
        res["medrot"].append(float(r.median()))
    m.train()
    s = {k: round(sum(v) / len(v), 1) for k, v in res.items()}
    print(f"EVAL {a.tag} {name}: {s}", flush=True)
    return s

# fixed train-eval items (10 frames from first 100 seqs)
ge = torch.Generator().manual_seed(7)
train_eval = []
for it in train[:100]:
    b = batch([it], 10, ge)
    train_eval.append({"cat": it["cat"], "feats": it["feats"][:0], "R": b["R_cam_from_world"][0], "t": b["t_cam_from_world"][0]})
ge = torch.Generator().manual_seed(7)
for k, it in enumerate(train[:100]):
    idx = torch.randperm(it["R"].shape[0], generator=ge)[:10]
    train_eval[k]["feats"] = it["feats"][idx]

t0 = time.time(); run = 0.0
for step in range(a.steps):
    n = int(torch.randint(a.nmin, a.nmax + 1, (1,), generator=g))
    bs = max(1, a.ipb // n) if a.ipb else a.bs
    ids = torch.randint(0, len(train), (bs,), generator=g)
    b = batch([train[i] for i in ids], n, g)
    loss, parts = model.compute_loss(b, g)
    opt.zero_grad(set_to_none=True); loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
    opt.step(); sched.step()
    if ema is not None:
        with torch.no_grad():
            for pe, pm in zip(ema.parameters(), model.parameters()): pe.lerp_(pm, 1 - a.ema)
    run = 0.98 * run + 0.02 * float(loss) if step else float(loss)
    if step % 250 == 0 or step == a.steps - 1:
        print(f"step {step} loss {run:.3f} {json.dumps({k: round(v, 3) for k, v in parts.items()})} {time.time() - t0:.0f}s", flush=True)
    if a.eval_every and step and step % a.eval_every == 0:
        evaluate(ema or model, tests["seen"][:100], "seen100")
m = ema or model
print("train time", time.time() - t0)
evaluate(m, train_eval, "train100")
evaluate(m, tests["seen"], "seen")
if "unseen" in tests: evaluate(m, tests["unseen"], "unseen")
torch.save(m.state_dict(), f"{W}/{a.tag}.pt")
