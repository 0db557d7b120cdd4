"""Training throughput (not a test): samples/s of the ``cpu`` and ``paper`` presets, and 1- vs
2-process DDP (gloo, CPU) of the ``tiny`` preset.

* ``cpu`` preset: the transformer trained on cached features (random features of the right size
  stand in for the EfficientNet-Lite0 cache; the backbone is not run during training).
* ``paper`` preset: the full model (DINO ViT-S/16 with random weights, fine-tuned, 224 px) on
  random images, a handful of steps on CPU, so only the order of magnitude means anything.
* DDP: ``quacamfm train --preset tiny`` on a synthetic dataset under ``torch.distributed.run``
  with 1 and 2 processes (wall time of the whole command, start-up included).

The ``cpu`` preset is timed as it stands (bf16 autocast, fused AdamW), in float32 and in float32
with the for-loop AdamW, in interleaved rounds (medians reported, and their ratio).

``--tokens frame,patch,patch:2,context,context:2`` instead compares trunk token modes of the
``cpu`` preset as it stands (``ModelConfig.tokens``; ``patch:K`` / ``context:K`` set
``patch_pool=K``), in interleaved rounds, and runs nothing else.

Usage::

    python benchmarks/train_throughput.py [--steps 5] [--n 8] [--b 4] [--rounds 3] [--skip-paper]
        [--skip-ddp] [--tokens frame,patch,patch:2,context,context:2]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch


def _batch(b: int, n: int, feat_dim: int | None, image_size: int | None, gen: torch.Generator):
    from quacamfm.geometry.quaternion import quat_to_rotmat

    q = torch.randn(b, n, 4, generator=gen)
    q = q / q.norm(dim=-1, keepdim=True)
    out = {"R_cam_from_world": quat_to_rotmat(q), "t_cam_from_world": torch.randn(b, n, 3,
                                                                                   generator=gen)}
    if feat_dim is not None:
        out["features"] = torch.randn(b, n, feat_dim, generator=gen)
    else:
        out["images"] = torch.rand(b, n, 3, image_size, image_size, generator=gen)
    return out


def bench_preset(name: str, steps: int, b: int, n: int, amp: str | None = None,
                 fused: bool = True, model_over: dict | None = None) -> float:
    """Median step time of preset ``name`` (its own ``optim.amp`` unless ``amp`` is given; the
    library's fused AdamW unless ``fused=False``; ``model_over`` sets ``ModelConfig`` fields)."""
    from quacamfm.methods import build_model
    from quacamfm.training.presets import get_preset
    from quacamfm.training.trainer import amp_dtype, autocast_context, build_optimizer

    cfg = get_preset(name)
    if amp is not None:
        cfg.optim.amp = amp
    if model_over:
        cfg.model = dataclasses.replace(cfg.model, **model_over)
    if name == "paper":
        cfg.model.backbone_weights = "random"
        model = build_model(cfg.model, build_backbone=True)
        feat_dim, size = None, cfg.model.image_size
    else:
        model = build_model(cfg.model, build_backbone=False)
        feat_dim, size = model.feat_dim, None
    opt = build_optimizer(model, cfg)
    if not fused:
        groups = [{"params": g["params"], "weight_decay": g["weight_decay"]}
                  for g in opt.param_groups]
        opt = torch.optim.AdamW(groups, lr=cfg.optim.lr, foreach=False)
    dtype = amp_dtype(cfg.optim.amp, "cpu")
    gen = torch.Generator().manual_seed(0)
    batch = _batch(b, n, feat_dim, size, gen)
    model.train()
    times = []
    for _ in range(steps + 2):  # the first two steps are warm-up
        t0 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        with autocast_context("cpu", dtype):
            loss, _ = model.compute_loss(batch, gen)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        times.append(time.perf_counter() - t0)
    per_step = sorted(times[2:])[steps // 2]
    sps = b / per_step
    tokens = f"tokens={cfg.model.tokens}" + (
        f" (patch_pool={cfg.model.patch_pool}, {model.net.num_patches} patches/frame)"
        if cfg.model.tokens in ("patch", "context") else "") + (
        f", context_layers={cfg.model.context_layers}" if cfg.model.tokens == "context" else "")
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    print(f"{name:6s} preset, {tokens}, {params / 1e6:.2f} M params, amp={cfg.optim.amp} "
          f"({dtype}), {'fused' if fused else 'for-loop'} AdamW: "
          f"B={b} N={n} time_repeats={cfg.model.time_repeats}: median {per_step * 1000:.1f} "
          f"ms/step, {sps:.2f} samples/s, {sps * n:.1f} images/s "
          f"(threads={torch.get_num_threads()})")
    return sps


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_ddp(steps: int) -> None:
    from quacamfm.data.synthetic import generate_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "data"
        generate_dataset(root, preset="tiny", seed=0, progress=False)
        for nproc in (1, 2):
            out = Path(tmp) / f"run{nproc}"
            cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node",
                   str(nproc), "--master_addr", "127.0.0.1", "--master_port", str(_port()),
                   "-m", "quacamfm.cli.main", "train", "--preset", "tiny", "--data", str(root),
                   "--out", str(out), "--steps", str(steps)]
            env = dict(os.environ, OMP_NUM_THREADS="1")
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                print(proc.stderr[-2000:])
                raise SystemExit(f"DDP run with {nproc} process(es) failed")
            import csv

            with open(out / "metrics.csv") as f:
                rows = list(csv.DictReader(f))
            sps = [float(r["samples_per_s"]) for r in rows[1:]] or [0.0]
            print(f"DDP tiny, {nproc} process(es), {steps} steps: wall {wall:.1f} s, "
                  f"median logged samples/s (global) {sorted(sps)[len(sps) // 2]:.1f}")


def bench_tokens(modes: list[str], steps: int, b: int, n: int, rounds: int) -> None:
    """Median step time (ms) of the ``cpu`` preset per token mode, over interleaved rounds."""
    overs = {}
    for mode in modes:
        tok, _, pool = mode.partition(":")
        overs[mode] = {"tokens": tok, "patch_pool": int(pool or 0)}
    ms: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(rounds):
        for mode in modes:
            ms[mode].append(1000.0 * b / bench_preset("cpu", steps, b, n, model_over=overs[mode]))
    med = {m: sorted(v)[len(v) // 2] for m, v in ms.items()}
    base = med[modes[0]]
    print("cpu preset, median ms/step over rounds: " + ", ".join(
        f"{m} {v:.0f} ({v / base:.2f}x)" for m, v in med.items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--b", type=int, default=4, help="samples per batch")
    ap.add_argument("--n", type=int, default=8, help="frames per sample")
    ap.add_argument("--ddp-steps", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=3, help="rounds of the cpu-preset comparison")
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument("--skip-ddp", action="store_true")
    ap.add_argument("--tokens", default=None,
                    help="only compare trunk token modes of the cpu preset: comma-separated "
                         "'frame', 'patch', 'patch:K' (patch_pool=K), 'context', 'context:K'")
    args = ap.parse_args()
    if args.tokens:
        bench_tokens(args.tokens.split(","), args.steps, args.b, args.n, args.rounds)
        return
    # the cpu preset as it stands, then without bf16 and with the for-loop AdamW of earlier
    # releases, interleaved so that the machine's load drifts alike over all three
    rates: dict[str, list[float]] = {"preset": [], "float32": [], "float32, for-loop": []}
    for _ in range(args.rounds):
        rates["preset"].append(bench_preset("cpu", args.steps, args.b, args.n))
        rates["float32"].append(bench_preset("cpu", args.steps, args.b, args.n, amp="none"))
        rates["float32, for-loop"].append(
            bench_preset("cpu", args.steps, args.b, args.n, amp="none", fused=False))
    med = {k: sorted(v)[len(v) // 2] for k, v in rates.items()}
    print("cpu preset, median samples/s over rounds: " + ", ".join(
        f"{k} {v:.1f}" for k, v in med.items()) + f"; preset / float32 for-loop = "
        f"{med['preset'] / med['float32, for-loop']:.2f}x")
    if not args.skip_paper:
        bench_preset("paper", max(1, args.steps // 2), max(1, args.b // 2), args.n)
    if not args.skip_ddp:
        bench_ddp(args.ddp_steps)


if __name__ == "__main__":
    main()
