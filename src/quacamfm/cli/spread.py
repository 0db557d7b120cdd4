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

    from quacamfm.data.datasets import parse_dataset_spec
    from quacamfm.evaluation.uncertainty import spread_error_study
    from quacamfm.outputs import check_output_file
    from quacamfm.utils import atomic_write_text

    if args.json:  # checked before the work: never over an input, a folder or a foreign file
        check_output_file(args.json, inputs=[parse_dataset_spec(args.data).root],
                          replaceable=_is_spread_result(args.json), flag="--json",
                          overwrite_flag=None, example="spread.json")
    res = spread_error_study(args.method, args.data, args.frames, args.hypotheses, args.seed,
                             args.steps, args.max_sequences, args.device)
    text = json.dumps(res, indent=2)
    print(text)
    if args.json:
        atomic_write_text(args.json, text + "\n")
    return 0


def _is_spread_result(path: str) -> bool:
    """Whether ``path`` is an earlier ``quacamfm spread --json`` result (which may be replaced)."""
    import json

    try:
        with open(path, encoding="utf-8") as f:
            obj = json.load(f)
    except (OSError, ValueError):
        return False
    return isinstance(obj, dict) and {"overall", "per_category", "first_vs_medoid"} <= set(obj)
