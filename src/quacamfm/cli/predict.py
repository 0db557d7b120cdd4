"""``quacamfm predict PHOTOS --out OUT``: cameras of a folder of photos, with every export.

Writes ``OUT/cameras.json`` (project JSON), ``OUT/colmap/``, ``OUT/transforms.json``,
``OUT/viewer.html`` (offline 3-D viewer of the flow), ``OUT/figures/*.png`` and, when the folder
has ground truth, ``OUT/score.json`` (both protocols). See :mod:`quacamfm.app.predict`.
"""

from __future__ import annotations

import argparse

from quacamfm.flow.solvers import DEFAULT_SOLVER, SOLVERS

__all__ = ["add_parser", "run", "add_common_options"]


def add_common_options(p: argparse.ArgumentParser) -> None:
    """Options shared by ``predict`` and ``demo``."""
    p.add_argument("--checkpoint", default=None, metavar="RUN_DIR_or_FILE",
                   help="training run directory or checkpoint file for the methods given "
                   "without one (default: the embedded checkpoint in quacamfm/assets)")
    p.add_argument("--hypotheses", "-K", type=int, default=1, metavar="K",
                   help="pose hypotheses per method; K > 1 adds a per-camera uncertainty and "
                   "exports their consensus (see --aggregate) (default 1)")
    p.add_argument("--aggregate", choices=["consensus", "medoid"], default="consensus",
                   help="with K > 1: export the consensus (the K aligned onto their medoid and "
                   "averaged; default) or the medoid hypothesis")
    p.add_argument("--steps", type=int, default=30, help="flow integration steps (default 30)")
    p.add_argument("--solver", choices=SOLVERS, default=DEFAULT_SOLVER,
                   help="ODE solver (default euler, the paper's)")
    p.add_argument("--prior-scale", type=float, default=1.0, metavar="S",
                   help="scale of the flow's prior draws, in [0, 1] (default 1, the paper's "
                   "sampling; 0: every hypothesis starts at the identity, deterministic)")
    p.add_argument("--seed", type=int, default=0, help="seed of the prior draw (default 0)")
    p.add_argument("--device", default="cpu", help="cpu or cuda[:i] (default cpu)")
    p.add_argument("--method", action="append", default=None, metavar="[LABEL=]NAME[:ARG]",
                   help="method to run, as for `quacamfm eval` (`quacamfm methods` lists the "
                   "catalog: quacamfm, quacamfm-guided, colmap, ...); a checkpoint method "
                   "without :CHECKPOINT uses --checkpoint. Repeat to compare methods side by "
                   "side in the viewer (the first is exported). Default: quacamfm-sfm (the "
                   "flow fused with geometry) when its extras are installed, else the method "
                   "the checkpoint holds")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "predict",
        help="predict the cameras of a folder of photos; write COLMAP, transforms.json, JSON, "
        "an offline 3-D viewer and figures",
        description="Predict camera poses for a folder of photos with a trained QuacamFM model "
        "and write the exports under --out (nothing is half-written on failure; only files "
        "an earlier export wrote are ever replaced).",
    )
    p.add_argument("photos", help="folder of photos (.jpg .png ...; or one with images/)")
    p.add_argument("--out", required=True, help="export folder")
    p.add_argument("--overwrite", action="store_true",
                   help="write into a non-empty --out that is not an earlier export (its files "
                   "are kept; a file of the same name as an export is never replaced unless an "
                   "earlier export wrote it). An --out that is, contains or lies inside the "
                   "photo folder, its ground truth or the checkpoint is always refused")
    add_common_options(p)
    return p


def print_result(res) -> None:
    from quacamfm.app.predict import format_score

    if res.score is not None:
        print(format_score(res.score))
    for r in res.runs:
        print(f"{r.label}: {int(r.posed.sum())} of {len(r.posed)} cameras posed, K = "
              f"{r.prediction.num_hypotheses}, {r.time_s:.2f} s")
    print(f"wrote {res.out}/: " + ", ".join(res.files))
    print(f"open {res.out / 'viewer.html'} in a browser (works offline)")


def run(args: argparse.Namespace) -> int:
    from quacamfm.app.predict import predict_folder

    res = predict_folder(
        args.photos, args.out, checkpoint=args.checkpoint, methods=args.method, prefer_sfm=True,
        hypotheses=args.hypotheses, steps=args.steps, solver=args.solver, seed=args.seed,
        prior_scale=args.prior_scale,
        device=args.device, progress=not args.no_progress, overwrite=args.overwrite,
        aggregate=args.aggregate,
    )
    print_result(res)
    return 0
