"""``quacamfm train``: train a pose model from a preset (one process, or many under torchrun).

Examples::

    quacamfm train --preset cpu --data data/synth --out runs/cpu --steps 3000
    quacamfm train --preset tiny --data /tmp/synth --out /tmp/run --set optim.lr=1e-3
    quacamfm train --out runs/cpu --resume              # continue a stopped run
    torchrun --nproc_per_node 2 -m quacamfm.cli.main train --preset paper --data CO3D --out r
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    from quacamfm.configs.train import config_help
    from quacamfm.training.presets import PRESETS

    keys = config_help()
    epilog = "configuration keys for --set (dotted):\n" + "\n".join(
        f"  {k}: {h}" for k, h in keys.items()
    )
    p = subparsers.add_parser(
        "train",
        help="train a pose model (presets paper / cpu / tiny)",
        description="Train a pose model. The resolved config is saved as <out>/config.json "
        "beside <out>/checkpoint.pt; metrics go to <out>/metrics.csv.",
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="training preset (default: cpu; with --resume the run's saved config)")
    p.add_argument("--data", default=None, help="dataset root (CO3D layout; synthetic too)")
    p.add_argument("--data-kind", choices=["co3d", "synthetic"], default=None,
                   help="dataset kind (default: the preset's)")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--steps", type=int, default=None, help="total optimiser steps")
    p.add_argument("--rotation-path", choices=["slerp", "lerp"], default=None,
                   help="slerp = QuacamFM, lerp = QuacamFM-lerp")
    p.add_argument("--method", default=None, help="model family (registry key, e.g. quacamfm)")
    p.add_argument("--resume", action="store_true",
                   help="continue from <out>/checkpoint.pt with <out>/config.json")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. optim.lr=1e-3 model.num_layers=2 "
                   "(repeatable)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random draw")
    p.add_argument("--device", default=None, help="auto, cpu, cuda or cuda:<i>")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def resolve_config(args: argparse.Namespace):
    """The TrainConfig of the command line (preset or saved config, then the overrides)."""
    from quacamfm.configs.train import apply_overrides, load_config
    from quacamfm.training.checkpoint import CONFIG_NAME
    from quacamfm.training.presets import get_preset

    out = Path(args.out)
    if args.resume:
        saved = out / CONFIG_NAME
        if not saved.is_file():
            raise FileNotFoundError(f"--resume: no saved config {saved} (nothing to resume)")
        cfg = load_config(saved)
        if args.preset is not None and get_preset(args.preset).model != cfg.model:
            raise ValueError(f"--resume: preset {args.preset!r} has another model config than "
                             f"the run in {saved}; drop --preset to resume it")
    else:
        cfg = get_preset(args.preset or "cpu")
    ov: dict = {"out_dir": str(out)}
    if args.data is not None:
        ov["data.root"] = str(args.data)
    if args.data_kind is not None:
        ov["data.kind"] = args.data_kind
    if args.steps is not None:
        ov["optim.total_steps"] = args.steps
    if args.rotation_path is not None:
        ov["model.rotation_path"] = args.rotation_path
    if args.method is not None:
        ov["model.method"] = args.method
        if args.method == "quacamfm-lerp":  # alias of QuacamFM with the lerp rotation path
            ov.update({"model.method": "quacamfm", "model.rotation_path": "lerp"})
    if args.seed is not None:
        ov["seed"] = args.seed
    if args.device is not None:
        ov["device"] = args.device
    cfg = apply_overrides(cfg, ov)
    return apply_overrides(cfg, list(args.overrides))


def run(args: argparse.Namespace) -> int:
    import torch

    from quacamfm.training.distributed import cleanup_distributed
    from quacamfm.training.trainer import Trainer

    cfg = resolve_config(args)
    if cfg.device == "cpu" or (cfg.device == "auto" and not torch.cuda.is_available()):
        torch.set_num_threads(max(1, torch.get_num_threads()))
    try:
        trainer = Trainer(cfg, resume=args.resume)
        if trainer.dist.is_main:
            print(f"quacamfm train: {len(trainer.dataset)} sequences, "
                  f"{trainer.dist.world_size} process(es) on {trainer.device}, "
                  f"step {trainer.step} -> {cfg.optim.total_steps}", flush=True)
        result = trainer.fit()
        if trainer.dist.is_main:
            print(f"checkpoint: {result.checkpoint}")
            print(f"config:     {Path(cfg.out_dir) / 'config.json'}")
            print(f"metrics:    {result.metrics}")
            print(f"final step {result.step}, loss {result.last_loss:.5f}")
    finally:
        cleanup_distributed()
    return 0
