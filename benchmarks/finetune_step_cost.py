"""Step cost of partial backbone fine-tuning (issue 17): the ablation arm ``runs/abl_context``
(preset ``cpu_v2``, at most 64 images per step) on cached features (k = 0) against the same
config with the top k backbone blocks trainable (images, no cache).

Times ``--steps`` optimiser steps per arm after ``--warmup`` untimed ones, each step including
its batch's loading (what a training run pays), and prints the median seconds per step, the
ratio to k = 0 and the projected time of 2,000 steps. Run with ``OMP_NUM_THREADS=1``::

    OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/finetune_step_cost.py \\
        --data data/synth_proc --cache data/feature_cache_proc --ks 0,1,2
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import torch

from quacamfm.configs.train import apply_overrides
from quacamfm.training.presets import get_preset
from quacamfm.training.trainer import Trainer


def time_arm(data: str, cache: str, k: int, steps: int, warmup: int, out: str) -> list[float]:
    over = [f"data.root={data}", "data.images_per_batch=64", "optim.total_steps=2000",
            f"feature_cache_dir={cache}", f"out_dir={out}/k{k}", "progress=false",
            "tensorboard=false"]
    if k:
        over += ["cache_features=false", f"model.backbone_trainable_blocks={k}"]
    cfg = apply_overrides(get_preset("cpu_v2"), over)
    tr = Trainer(cfg)
    loader, _ = tr._epoch_loader(0)
    it = iter(loader)
    times = []
    for i in range(warmup + steps):
        t0 = time.perf_counter()
        batch = next(it)
        tr.train_step(batch)
        dt = time.perf_counter() - t0
        if i >= warmup:
            times.append(dt)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--cache", required=True, help="feature cache of the frozen backbone")
    ap.add_argument("--ks", default="0,1,2")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=2)
    a = ap.parse_args()
    print(f"torch threads: {torch.get_num_threads()}")
    med0 = None
    with tempfile.TemporaryDirectory() as out:
        for k in (int(v) for v in a.ks.split(",")):
            t = time_arm(a.data, a.cache, k, a.steps, a.warmup, out)
            med = statistics.median(t)
            med0 = med if k == 0 else med0
            ratio = f", {med / med0:.2f}x k=0" if med0 else ""
            print(f"k={k}: median {med:.3f} s/step over {len(t)} steps (min {min(t):.3f}, max "
                  f"{max(t):.3f}){ratio}; 2000 steps = {2000 * med / 60:.1f} min", flush=True)


if __name__ == "__main__":
    main()
