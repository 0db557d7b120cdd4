"""``quacamfm train``: train a pose model from a preset (one process, or many under torchrun).

Examples::

    quacamfm train --preset cpu --data data/synth --out runs/cpu --steps 3000
    quacamfm train --preset tiny --data /tmp/synth --out /tmp/run --set optim.lr=1e-3
    quacamfm train --out runs/cpu --resume              # continue a stopped run
    torchrun --nproc_per_node 2 -m quacamfm.cli.main train --preset paper --data CO3D --out r

Ctrl-C (SIGINT) or SIGTERM during training finishes the step in progress, writes the checkpoint
(atomically), prints one line saying where and exits with 130 / 143; ``--resume`` continues
exactly from there.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

from quacamfm.outputs import OutputError, check_not_input, check_writable

__all__ = ["add_parser", "run", "resolve_config", "RESUME_MAY_CHANGE"]

#: config keys that ``--resume`` may change without ``--allow-config-change`` (they do not
#: change what is trained: where, on which device, how long, how it is logged)
RESUME_MAY_CHANGE = ("out_dir", "optim.total_steps", "device", "progress", "tensorboard",
                     "log_every", "ckpt_every", "data.num_workers")
_RUN_FILES = ("checkpoint.pt", "config.json", "metrics.csv")


def add_parser(subparsers) -> argparse.ArgumentParser:
    from quacamfm.configs.train import config_help
    from quacamfm.training.presets import PRESETS

    keys = config_help()
    epilog = "configuration keys for --set (dotted):\n" + "\n".join(
        f"  {k}: {h}" for k, h in keys.items()
    )
    p = subparsers.add_parser(
        "train",
        help="train a pose model (presets paper / cpu / cpu_v2 / cpu_proc / tiny)",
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
    p.add_argument("--method", default=None, help="a learned method of the catalog: quacamfm, "
                   "quacamfm-lerp, posereg or diffusion (`quacamfm methods`)")
    p.add_argument("--resume", action="store_true",
                   help="continue from <out>/checkpoint.pt with <out>/config.json; options "
                   "that change the saved config (other than --steps, --device and logging) "
                   "are refused unless --allow-config-change")
    p.add_argument("--allow-config-change", action="store_true",
                   help="with --resume: accept a config that differs from the saved one "
                   "(config.json is rewritten)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (its checkpoint, config and "
                   "metrics) instead of refusing")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. optim.lr=1e-3 model.num_layers=2 "
                   "(repeatable)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random draw")
    p.add_argument("--device", default=None, help="auto, cpu, cuda or cuda:<i>")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def train_method_config(name: str) -> dict:
    """The ModelConfig fields that the learned catalog method ``name`` fixes."""
    from quacamfm.methods import get_method, learned_methods

    try:
        spec = get_method(name)
    except ValueError as exc:
        raise ValueError(f"--method: {exc}") from None
    if not spec.learns:
        raise ValueError(f"--method {name}: this method does not train; the learned methods "
                         f"are {', '.join(learned_methods())}")
    return dict(spec.config)


def resolve_config(args: argparse.Namespace):
    """The TrainConfig of the command line (preset or saved config, then the overrides)."""
    from quacamfm.configs.train import apply_overrides, load_config
    from quacamfm.training.checkpoint import CONFIG_NAME
    from quacamfm.training.presets import get_preset

    out = Path(args.out)
    saved_cfg = None
    if args.resume:
        saved = out / CONFIG_NAME
        if not saved.is_file():
            raise FileNotFoundError(f"--resume: no saved config {saved} (nothing to resume)")
        cfg = saved_cfg = load_config(saved)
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
    if args.method is not None:  # the ModelConfig fields the catalog entry fixes
        fixed = train_method_config(args.method)
        if args.rotation_path is not None and fixed.get("rotation_path", args.rotation_path) \
                != args.rotation_path:
            raise ValueError(f"--method {args.method} trains rotation_path="
                             f"{fixed['rotation_path']!r}, not --rotation-path "
                             f"{args.rotation_path}; give one of the two")
        ov.update({f"model.{k}": v for k, v in fixed.items()})
    if args.rotation_path is not None:
        ov["model.rotation_path"] = args.rotation_path
    if args.seed is not None:
        ov["seed"] = args.seed
    if args.device is not None:
        ov["device"] = args.device
    cfg = apply_overrides(cfg, ov)
    cfg = apply_overrides(cfg, list(args.overrides))
    if saved_cfg is not None and not getattr(args, "allow_config_change", False):
        diff = config_diff(saved_cfg, cfg, ignore=RESUME_MAY_CHANGE)
        if diff:
            shown = "; ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in diff.items())
            raise ValueError(f"--resume: the options change the run's saved config "
                             f"{out / CONFIG_NAME} ({shown}); pass --allow-config-change to "
                             "resume with the new values, or drop those options")
    return cfg


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def config_diff(old, new, ignore=()) -> dict[str, tuple]:
    """Dotted keys whose values differ between two TrainConfigs -> ``(old, new)``."""
    a, b = _flat(old.to_dict()), _flat(new.to_dict())
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b))
            if k not in ignore and a.get(k) != b.get(k)}


def _check_out(args: argparse.Namespace) -> None:
    """Before any work: a run folder, writable, not the data, and not a finished run that
    would be replaced without --resume or --overwrite."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file, not a folder (the run directory)")
    if args.resume and args.overwrite:
        raise ValueError("--resume continues the run in --out, --overwrite replaces it: "
                         "give one of them")
    check_writable(out)
    if args.data is not None:
        check_not_input(out, [args.data])
    held = [n for n in _RUN_FILES if (out / n).exists()]
    if held and not args.resume and not args.overwrite:
        raise OutputError(f"--out {out} already holds a run ({', '.join(held)}); pass --resume "
                          "to continue it or --overwrite to replace it, or choose another folder")


class _Stopped(KeyboardInterrupt):
    """SIGINT / SIGTERM outside the training steps (nothing to checkpoint yet)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _install_handlers(state: dict) -> dict:
    def handler(signum, _frame):
        tr = state.get("trainer")
        if state.get("fitting") and tr is not None and tr.stop_signal is None:
            tr.request_stop(signum)  # finish this step, write the checkpoint, return
            return
        raise _Stopped(signum)

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread
            pass
    return old


def run(args: argparse.Namespace) -> int:
    import torch

    from quacamfm.training.distributed import cleanup_distributed
    from quacamfm.training.trainer import Trainer

    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    _check_out(args)
    cfg = resolve_config(args)
    if cfg.device == "cpu" or (cfg.device == "auto" and not torch.cuda.is_available()):
        torch.set_num_threads(max(1, torch.get_num_threads()))
    state: dict = {}
    old = _install_handlers(state)
    try:
        trainer = state["trainer"] = Trainer(cfg, resume=args.resume)
        if trainer.dist.is_main:
            print(f"quacamfm train: {len(trainer.dataset)} sequences, "
                  f"{trainer.dist.world_size} process(es) on {trainer.device}, "
                  f"step {trainer.step} -> {cfg.optim.total_steps}, "
                  f"precision {trainer.precision}", flush=True)
        state["fitting"] = True
        result = trainer.fit()
        state["fitting"] = False
        if result.stopped is not None:
            if trainer.dist.is_main:
                print(f"quacamfm train: stopped by {signal.Signals(result.stopped).name} at step "
                      f"{result.step}; checkpoint written to {result.checkpoint} (continue with "
                      f"`quacamfm train --out {cfg.out_dir} --resume`)", flush=True)
            return 128 + int(result.stopped)
        if trainer.dist.is_main:
            print(f"checkpoint: {result.checkpoint}")
            print(f"config:     {Path(cfg.out_dir) / 'config.json'}")
            print(f"metrics:    {result.metrics}")
            print(f"final step {result.step}, loss {result.last_loss:.5f}")
    except _Stopped as exc:
        tr = state.get("trainer")
        last = tr.ckpt_path if tr is not None and tr.ckpt_path.is_file() else None
        print(f"quacamfm train: stopped by {signal.Signals(exc.signum).name} "
              + ("before training started; no checkpoint written" if last is None else
                 f"; the last complete checkpoint is {last}"), flush=True)
        return 128 + exc.signum
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        cleanup_distributed()
    return 0
