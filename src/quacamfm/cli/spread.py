"""``quacamfm spread``: does the spread of K hypotheses predict the per-camera error? (Spearman
rank correlation, overall, per category and on the symmetric categories; see
:mod:`quacamfm.evaluation.uncertainty`)."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "spread", help="correlate the spread of K hypotheses with the per-camera error",
        description="Run a method with K hypotheses on a dataset and print whether each "
        "camera's spread around the medoid predicts that camera's error (Spearman).")
    p.add_argument("--method", required=True, metavar="[LABEL=]NAME[:ARG]",
                   help="method spec, e.g. quacamfm:RUN_DIR (`quacamfm methods` lists them)")
    p.add_argument("--data", required=True, metavar="SPEC", help="dataset spec, e.g. "
                   "synthetic:ROOT:all (as for `quacamfm eval`)")
    p.add_argument("--frames", type=int, default=10, help="frames per item (default 10)")
    p.add_argument("--hypotheses", "-K", type=int, default=8, help="hypotheses per item (>= 2)")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-sequences", type=int, default=None)
    p.add_argument("--device", default="cpu")
    p.add_argument("--json", default=None, help="also write the result to this JSON file")
    return p


def run(args: argparse.Namespace) -> int:
    import json

    from quacamfm.evaluation.uncertainty import spread_error_study
    from quacamfm.utils import atomic_write_text

    res = spread_error_study(args.method, args.data, args.frames, args.hypotheses, args.seed,
                             args.steps, args.max_sequences, args.device)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        atomic_write_text(args.json, text + "\n")
    return 0
