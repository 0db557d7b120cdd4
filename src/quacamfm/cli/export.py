"""``quacamfm export RUN OUT.pt``: a small inference-only checkpoint (e.g. the embedded one)."""

from __future__ import annotations

import argparse

from quacamfm.training.checkpoint import export_inference_checkpoint


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "export",
        help="write a small inference-only checkpoint (EMA weights, float16) from a run",
        description=export_inference_checkpoint.__doc__,
    )
    p.add_argument("run", help="run directory or checkpoint file")
    p.add_argument("out", help="output .pt file: one self-contained file (the config inside "
                   "it); an existing file is replaced only if it is an earlier export")
    p.add_argument("--float32", action="store_true", help="keep float32 weights")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def run(args: argparse.Namespace) -> int:
    path = export_inference_checkpoint(args.run, args.out, half=not args.float32)
    print(f"wrote {path} ({path.stat().st_size / 2**20:.1f} MiB; self-contained: its config is "
          "inside)")
    return 0
