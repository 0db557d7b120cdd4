"""Median cost of one training step of the `cpu` preset on cached batches (fifth round).

``python step_cost.py MODE IMAGES_PER_BATCH`` with MODE ``eager`` or ``compile`` (the trunk's
encoder through ``torch.compile(dynamic=True)``): builds the preset's Trainer on the feature
cache ``$QUACAMFM_CACHE`` (default ``data/feature_cache_cpu``), takes the first batches of an
epoch (at most 150, about 9,000 images) into memory and times ``Trainer.train_step`` on each
(optimiser, EMA and clipping included; the data loading is not). Prints the median over the
batches after the first 30 and the time of the first 60 (compilation shows there).
"""
import dataclasses
import os
import sys
import time

import torch

from quacamfm.training.presets import get_preset
from quacamfm.training.trainer import Trainer

from _common import DATA, W

mode, ipb = sys.argv[1], int(sys.argv[2])
cfg = get_preset("cpu")
cfg = dataclasses.replace(
    cfg, out_dir=os.path.join(W, "step_cost_run"), tensorboard=False, progress=False,
    feature_cache_dir=os.environ.get("QUACAMFM_CACHE", "data/feature_cache_cpu"),
    data=dataclasses.replace(cfg.data, root=DATA, images_per_batch=ipb))
tr = Trainer(cfg)
net = tr.model.net
if mode == "compile":
    net.encoder = torch.compile(net.encoder, dynamic=True)
loader, _ = tr._epoch_loader(0)
batches = [b for _, b in zip(range(min(150, 9000 // ipb)), loader)]
T = []
for b in batches:
    t0 = time.perf_counter()
    tr.train_step(b)
    T.append(time.perf_counter() - t0)
rest = sorted(T[30:])
print(mode, ipb, "median ms", round(rest[len(rest) // 2] * 1e3, 1),
      "first 60 steps s", round(sum(T[:60]), 1))
