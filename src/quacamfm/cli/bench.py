"""``quacamfm bench``: inference time per method and frame count (the paper's table)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from quacamfm.flow.solvers import DEFAULT_SOLVER, SOLVERS
from quacamfm.outputs import check_output_dir

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "bench",
        help="inference-time benchmark (median wall time, backbone vs flow, floor, memory)",
        description="Time each method on N random images for each N: median wall time over "
        "--repeats runs after a warm-up, split into backbone and flow steps, the cost per step, "
        "the floor (one backbone pass + STEPS velocity passes timed in isolation) and the "
        "actual/floor ratio, and peak memory (CUDA max allocated on GPU, process peak RSS on "
        "CPU).",
    )
    p.add_argument("--method", action="append", default=[], metavar="[LABEL=]NAME[:ARG]",
                   help="method to time, repeatable (quacamfm:RUN_DIR, oracle, random, ...; "
                   "`quacamfm methods` lists the catalog)")
    p.add_argument("--frames", default="5,10,20", help="frame counts (default 5,10,20)")
    p.add_argument("--hypotheses", type=int, default=1, metavar="K", help="samples (default 1)")
    p.add_argument("--steps", type=int, default=30, help="integration steps (default 30)")
    p.add_argument("--solver", default=DEFAULT_SOLVER, choices=SOLVERS)
    p.add_argument("--repeats", type=int, default=5, help="timed runs per setting (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--out", metavar="OUT", help="also write bench.json and bench.md into the "
                   "folder OUT (checked before the benchmark runs; files of an earlier bench "
                   "are replaced, other files kept)")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    return p


def run(args: argparse.Namespace) -> int:
    from quacamfm.evaluation.bench import bench_paper_table, bench_table, run_bench, write_bench

    if not args.method:
        raise ValueError("give at least one --method (e.g. --method quacamfm:RUN_DIR)")
    if args.out:
        out = Path(args.out)
        owned = ["bench.json", "bench.md"] if _earlier_bench(out / "bench.json") else None
        check_output_dir(out, owned=owned, names=["bench.json", "bench.md"], overwrite=True,
                         what="`quacamfm bench` output")
    res = run_bench(args.method, frames=args.frames, num_hypotheses=args.hypotheses,
                    steps=args.steps, solver=args.solver, repeats=args.repeats,
                    device=args.device, seed=args.seed)
    print(bench_paper_table(res))
    print()
    print(bench_table(res))
    if args.out:
        files = write_bench(res, args.out)
        print(f"\nwrote {files['bench_json']} and {files['bench_md']}")
    return 0


def _earlier_bench(path: Path) -> bool:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(obj, dict) and "config" in obj and "rows" in obj
