"""``quacamfm score PRED GT``: score camera predictions against ground truth.

Any file ``quacamfm.io.read_cameras`` reads (COLMAP text model, ``transforms.json``,
``gt_cameras.npz``, the project's JSON) works for either side; cameras are matched by image name.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from quacamfm.outputs import check_output_file

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "score",
        help="score predicted cameras against ground truth (both published protocols)",
        description="Score predicted cameras against ground-truth cameras, matched by image "
        "name. A ground-truth image missing from the prediction counts as a failure; predicted "
        "names the ground truth lacks are ignored (with a warning). A prediction file holding "
        "NaN or infinite values is refused, naming the image (leave such an image out of the "
        "file: it then counts as a failure). Exit status 1 when fewer than two ground-truth "
        "images have a prediction (nothing can be scored, e.g. names that do not match).",
    )
    p.add_argument("pred", help="predicted cameras (any format quacamfm.io.read_cameras reads)")
    p.add_argument("gt", help="ground-truth cameras (same formats)")
    p.add_argument("--protocol", choices=["both", "posediffusion", "relpose"], default="both",
                   help="posediffusion: RRA/RTA@5/15/30 and AUC@30 over pairs i<j; relpose: "
                   "rotation accuracy @15 deg and camera-centre accuracy @0.1 (default: both)")
    p.add_argument("--json", metavar="OUT", default=None,
                   help="also write the full result (per-pair errors) as JSON to the file OUT "
                   "(an existing file is replaced only if it is an earlier score result)")
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    return p


def _earlier_result(path: Path) -> bool:
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(obj, dict) and {"pred", "gt", "num_gt", "num_matched"} <= set(obj)


def run(args: argparse.Namespace) -> int:
    from quacamfm.evaluation.score import format_table, score_files
    from quacamfm.utils import atomic_write_json

    if args.json:
        out = Path(args.json)
        check_output_file(out, inputs=[args.pred, args.gt], flag="--json",
                          replaceable=_earlier_result(out), overwrite_flag=None,
                          example="score.json")
    result = score_files(args.pred, args.gt, protocol=args.protocol)
    print(format_table(result))
    if args.json:
        atomic_write_json(args.json, result)
        print(f"wrote {args.json}")
    if result["num_gt"] >= 2 and result["num_matched"] < 2:
        print(f"quacamfm score: error: only {result['num_matched']} of the {result['num_gt']} "
              f"ground-truth images of {args.gt} have a usable prediction in {args.pred}: "
              "nothing could be scored (do the image names match?)", file=sys.stderr)
        return 1
    return 0
