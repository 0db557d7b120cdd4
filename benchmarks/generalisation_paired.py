"""Paired comparison of two methods of the generalisation table (issue 17), item by item.

    python benchmarks/generalisation_paired.py out/gen_abl/Frame16k out/gen_abl/Old \
        [--sets heldout,proc,re10k,v1] [--out docs/generalisation/paired_frame16k_old.md]

Reads ``A/<set>/metrics.json`` and ``B/<set>/metrics.json`` (written by
``benchmarks/generalisation.py``: the same test items and seeds for every method) and compares,
on the items both have, the per-item mean rotation and translation-direction errors of the
first hypothesis: medians, on how many items A is lower, and the two-sided Wilcoxon
signed-rank p-value. A difference of a point or two in RRA@15 over 100 items is often within
the item-to-item spread; this says whether it is.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon


def _errors(run: Path, name: str) -> tuple[str, dict[tuple[int, str], tuple[float, float]]]:
    path = run / name / "metrics.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no results of set {name!r} for {run}")
    d = json.loads(path.read_text())
    methods = list(d["methods"])
    if len(methods) != 1:
        raise ValueError(f"{path}: holds {len(methods)} methods ({methods}); pass one-method runs")
    return methods[0], {(s["index"], s["sequence"]): (s["mean_rot_err_deg_first"],
                                                      s["mean_trans_err_deg_first"])
                        for s in d["samples"]}


def compare(a: Path, b: Path, sets: list[str]) -> str:
    rows = []
    for name in sets:
        la, ea = _errors(a, name)
        lb, eb = _errors(b, name)
        keys = sorted(set(ea) & set(eb))
        if not keys:
            raise ValueError(f"set {name!r}: {a} and {b} share no test item")
        cells = [name, str(len(keys))]
        for j in (0, 1):
            x = np.array([ea[k][j] for k in keys])
            y = np.array([eb[k][j] for k in keys])
            p = wilcoxon(x, y).pvalue if np.any(x != y) else 1.0
            cells.append(f"{np.median(x):.1f} / {np.median(y):.1f} | {(x < y).sum()} | {p:.2g}")
        rows.append("| " + " | ".join(cells) + " |")
    head = (f"A = {la}, B = {lb}: per-item mean errors of the first hypothesis (degrees), "
            "median A / median B, items where A is lower, Wilcoxon signed-rank p (two-sided).\n\n"
            "| set | items | rotation: medians | A lower | p | translation: medians | A lower "
            "| p |\n|---|---:|---:|---:|---:|---:|---:|---:|")
    return head + "\n" + "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--sets", default="heldout,proc,re10k,v1")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    text = compare(args.a, args.b, [s for s in args.sets.split(",") if s])
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
