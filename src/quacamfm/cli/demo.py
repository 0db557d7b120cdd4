"""``quacamfm demo [--out demo_out] [--photos FOLDER]``: an end-to-end run with no downloads.

Renders a few seeded synthetic sequences, predicts them with the embedded checkpoint (or
``--checkpoint``), scores them and writes the viewer and figures; with ``--photos`` runs
``quacamfm predict`` on that folder instead. See :mod:`quacamfm.app.demo`.
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    from .predict import add_common_options

    p = subparsers.add_parser(
        "demo",
        help="end-to-end demo on synthetic sequences (or --photos FOLDER), no downloads",
        description="Render a few synthetic sequences, predict their cameras with the embedded "
        "checkpoint, score them and write an offline 3-D viewer and figures.",
    )
    p.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--photos", default=None, metavar="FOLDER",
                   help="predict this folder of photos instead of synthetic sequences")
    p.add_argument("--sequences", type=int, default=3, help="synthetic sequences (default 3)")
    p.add_argument("--frames", type=int, default=8, help="frames per sequence (default 8)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty --out that is not an earlier demo")
    add_common_options(p)
    return p


def run(args: argparse.Namespace) -> int:
    from quacamfm.app.demo import run_demo

    from .predict import print_result

    summary = run_demo(
        args.out, checkpoint=args.checkpoint, photos=args.photos, num_sequences=args.sequences,
        num_frames=args.frames, seed=args.seed, hypotheses=args.hypotheses, steps=args.steps,
        solver=args.solver, device=args.device, methods=args.method,
        progress=not args.no_progress, overwrite=args.overwrite, aggregate=args.aggregate,
    )
    if args.photos is not None:
        print_result(summary["results"][0])
        return 0
    for row in summary["sequences"]:
        for label, m in row.items():
            if isinstance(m, dict):
                pd, rp = m["posediffusion"], m["relpose"]
                print(f"{row['sequence']:<32} {label}: RRA@15 {pd['RRA@15']:.1f}  RTA@15 "
                      f"{pd['RTA@15']:.1f}  AUC@30 {pd['AUC@30']:.1f}  RotAcc@15 "
                      f"{rp['RotAcc@15']:.1f}  CC@0.1 {rp['CamCentreAcc@0.1']:.1f}")
    for label, m in summary["mean"].items():
        pd = m["posediffusion"]
        print(f"{'mean':<32} {label}: RRA@15 {pd['RRA@15']:.1f}  RTA@15 {pd['RTA@15']:.1f}  "
              f"AUC@30 {pd['AUC@30']:.1f}")
    print(f"checkpoint: {summary['checkpoint']}")
    print(f"wrote {summary['out']}/ (summary.json, data/, one export per sequence)")
    for row in summary["sequences"]:
        print(f"  viewer: {summary['out']}/{row['viewer']}")
    return 0
