"""``quacamfm eval``: evaluate methods on a test set and write tables, CSV, JSON and plots.

Examples::

    quacamfm eval --method quacamfm:runs/tiny --method oracle --method random \\
        --data synthetic:data/synth:unseen --frames 3:20 --hypotheses 5 --out eval/tiny
    quacamfm eval --method quacamfm:runs/tiny --data co3d:/data/co3d --sweep steps=20,30,50,80 \\
        --out eval/steps
    quacamfm eval report eval/a eval/b --out eval/merged    # merge metrics.json files
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from quacamfm.flow.solvers import DEFAULT_SOLVER, SOLVERS
from quacamfm.outputs import check_output_dir

__all__ = ["add_parser", "run"]

_REPORT_FILES = ["metrics.json", "metrics.csv", "tables.md", "plots"]


def _owned(out: Path) -> list[str] | None:
    """The files an earlier eval wrote into ``out`` (its metrics.json), else None."""
    try:
        obj = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not (isinstance(obj, dict) and str(obj.get("format", "")).startswith("quacamfm-eval")):
        return None
    plots = [Path(p).name for p in (obj.get("files") or {}).get("plots", [])]
    return _REPORT_FILES + [f"plots/{n}" for n in plots]


def _check_out(out: str | None, inputs: list) -> None:
    """Before any work: a writable folder, not an input, no foreign file of the report's names
    (an earlier eval's are replaced; other files are kept)."""
    if out:
        p = Path(out)
        check_output_dir(p, inputs=inputs, owned=_owned(p) if p.is_dir() else None,
                         names=_REPORT_FILES, overwrite=True, what="`quacamfm eval` output")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "eval",
        help="evaluate pose methods (tables, CSV, JSON, plots); 'eval report DIR...' merges",
        description="Evaluate one or several methods on the same test items (protocol sampling, "
        "seed 0) for one or several frame counts, and write metrics.json, metrics.csv, "
        "tables.md and plots/ under --out. 'quacamfm eval report OUT1 OUT2 ... [--out DIR]' "
        "merges earlier metrics.json files into one comparison table instead.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("report", nargs="*", metavar="report OUT",
                   help="'report' followed by folders / metrics.json files to merge")
    p.add_argument("--method", action="append", default=[], metavar="[LABEL=]NAME[:ARG]",
                   help="method to evaluate, repeatable: quacamfm:RUN_DIR, oracle, random, ... "
                   "(`quacamfm methods` lists the catalog); LABEL= names its table row")
    p.add_argument("--data", metavar="SPEC", help="synthetic:ROOT[:seen|unseen|all], "
                   "co3d:ROOT[:seen|unseen|all|cat1,cat2], re10k:ROOT or photos:FOLDER")
    p.add_argument("--frames", default="10", help="N, A:B (inclusive) or N1,N2,... (default 10; "
                   "the paper sweeps 3:20)")
    p.add_argument("--hypotheses", type=int, default=1, metavar="K",
                   help="samples per item; with K > 1 the oracle best-of-K is also reported")
    p.add_argument("--seed", type=int, default=0, help="protocol and sampling seed (default 0)")
    p.add_argument("--steps", type=int, default=30, help="integration steps (default 30)")
    p.add_argument("--solver", default=DEFAULT_SOLVER, choices=SOLVERS,
                   help="ODE solver (default euler)")
    p.add_argument("--prior-scale", type=float, default=1.0, metavar="S",
                   help="scale of the flow models' prior draws, in [0, 1] (default 1, the "
                   "paper's sampling; 0 starts every camera at the identity, deterministic); "
                   "the other methods ignore it")
    p.add_argument("--split", default="test", choices=["test", "val"],
                   help="the split of a synthetic / CO3D-format dataset to evaluate (default "
                   "test; val to choose settings without touching the test split)")
    p.add_argument("--protocol", action="append", choices=["posediffusion", "relpose"],
                   help="protocol(s) to report (default both)")
    p.add_argument("--sweep", metavar="KEY=V1,V2", help="ablation: steps=20,30,50,80 | "
                   "solver=euler,heun,midpoint | prior_scale=0,0.5,1 | backbone=RUN_A,RUN_B")
    p.add_argument("--max-sequences", type=int, default=None, metavar="M",
                   help="at most M test items per category (quick runs)")
    p.add_argument("--min-frames", type=int, default=None,
                   help="override the dataset's minimum sequence length filter (CO3D: 50)")
    p.add_argument("--focal-guess", type=float, default=None, metavar="F",
                   help="photos:FOLDER only: give the methods the focal guess F x max(H, W) "
                   "instead of the ground truth's intrinsics (its poses still score them), as "
                   "`quacamfm predict` does for photos without calibration (its default 1.2)")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--out", metavar="OUT", help="output folder (required except to only print "
                   "a merged report)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    return p


def _print_summary(results: dict, files: dict | None) -> None:
    from quacamfm.evaluation.report import markdown_table
    from quacamfm.evaluation.results import result_frames, result_protocols, result_selections

    for proto in result_protocols(results):
        for n in result_frames(results):
            for sel in result_selections(results):
                table = markdown_table(results, proto, n, sel)
                if table:
                    title = "first hypothesis" if sel == "first" else "best of K (oracle)"
                    print(f"\n{proto}, N = {n}, {title}\n{table}")
    if files:
        print(f"\nwrote {files['metrics_json']}, {files['metrics_csv']}, {files['tables_md']} "
              f"and {len(files['plots'])} plots")


def run(args: argparse.Namespace) -> int:
    from quacamfm.evaluation import report as rep

    if args.report:
        if args.report[0] != "report":
            raise ValueError(f"unexpected argument {args.report[0]!r}: the only positional form "
                             "is 'quacamfm eval report OUT1 OUT2 ...'")
        paths = args.report[1:]
        if not paths:
            raise ValueError("'quacamfm eval report' needs at least one results folder")
        _check_out(args.out, paths)
        merged = rep.merge_results([rep.load_results(p) for p in paths])
        files = rep.write_report(merged, args.out, plots=not args.no_plots) if args.out else None
        _print_summary(merged, files)
        return 0
    if not args.method:
        raise ValueError("give at least one --method (e.g. --method oracle)")
    if not args.data:
        raise ValueError("give the test set with --data SPEC (e.g. co3d:/data/co3d:seen)")
    if not args.out:
        raise ValueError("give an output folder with --out OUT")
    from quacamfm.data.datasets import parse_dataset_spec
    from quacamfm.evaluation.runner import run_eval

    _check_out(args.out, [parse_dataset_spec(args.data).root])
    from quacamfm.evaluation.sweeps import run_sweep

    opts = {} if args.min_frames is None else {"min_frames": args.min_frames}
    if args.focal_guess is not None:
        if parse_dataset_spec(args.data).kind != "photos":
            raise ValueError(f"--focal-guess applies to photos:FOLDER data only, got "
                             f"--data {args.data}")
        opts |= {"focal_guess": args.focal_guess, "gt_intrinsics": False}
    kwargs = dict(num_frames=args.frames, num_hypotheses=args.hypotheses, seed=args.seed,
                  steps=args.steps, solver=args.solver, prior_scale=args.prior_scale,
                  split=args.split,
                  protocols=tuple(args.protocol or ("posediffusion", "relpose")),
                  out_dir=None, device=args.device, max_sequences=args.max_sequences,
                  dataset_options=opts)
    if args.sweep:
        results = run_sweep(args.method, args.sweep, args.data, **kwargs)
    else:
        results = run_eval(args.method, args.data, **kwargs)
    files = rep.write_report(results, args.out, plots=not args.no_plots)
    _print_summary(results, files)
    return 0
