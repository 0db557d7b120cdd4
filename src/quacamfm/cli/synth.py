"""``quacamfm synth OUT``: generate the embedded synthetic CO3Dv2-format dataset."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "synth",
        help="generate the synthetic CO3Dv2-format dataset",
        description="Render procedurally generated sequences (world +Y up) and "
        "write them in the CO3Dv2 layout (frame/sequence annotations, set lists, JPEG images, "
        "PNG masks, synth_meta.json). Deterministic in --seed.",
    )
    p.add_argument("out", metavar="OUT", help="dataset root to create (must be absent or empty)")
    p.add_argument("--preset", default="tiny",
                   choices=["tiny", "small", "default", "proc", "proc_deform", "proc_arc",
                            "proc_deform_large", "proc_tiny"],
                   help="frozen preset (default: tiny). tiny / small / default: version 1.0, "
                   "14 fixed object categories; proc: version 2.0, a new procedural object or "
                   "scene per sequence (object orbits, rooms, forward-facing, walk-throughs also "
                   "written as RealEstate10K) plus a held-out renderer style (the unseen "
                   "split); proc_deform: version 2.1, proc plus random affine deformations of "
                   "the objects, 12 frames, more sequences; proc_arc: version 2.2, proc_deform "
                   "with object orbits on partial arcs and through narrower lenses; "
                   "proc_deform_large: proc_deform "
                   "with 1.8 x the sequences; proc_tiny: proc at test scale")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--workers", type=int, default=1, help="rendering processes (default 1)")
    p.add_argument("--categories", nargs="+", default=None, metavar="CAT",
                   help="only these categories (e.g. synth_mug synth_ball)")
    p.add_argument("--num-sequences", type=int, default=None, metavar="N",
                   help="sequences per category (overrides the preset)")
    p.add_argument("--num-frames", type=int, default=None, metavar="N",
                   help="frames per sequence (overrides the preset)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a non-empty OUT once the new dataset is complete")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    return p


def run(args: argparse.Namespace) -> int:
    from quacamfm.data.synthetic import generate_dataset

    out = generate_dataset(
        args.out,
        preset=args.preset,
        seed=args.seed,
        workers=args.workers,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        categories=args.categories,
        num_sequences=args.num_sequences,
        num_frames=args.num_frames,
    )
    print(f"wrote synthetic dataset to {out}")
    return 0
