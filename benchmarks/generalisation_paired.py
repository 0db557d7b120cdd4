"""Paired comparison of two methods of the generalisation table (issue 17), item by item.

    python benchmarks/generalisation_paired.py out/gen_abl/Frame16k out/gen_abl/Old \
        [--sets heldout,proc,re10k,v1] [--out docs/generalisation/paired_frame16k_old.md]
    python benchmarks/generalisation_paired.py out/gen_x20/A out/gen_x20/B --subsets apple,fox

Reads ``A/<set>/metrics.json`` and ``B/<set>/metrics.json`` (written by
``benchmarks/generalisation.py``: the same test items and seeds for every method) and compares,
on the items both have, the per-item mean rotation and translation-direction errors of the
first hypothesis: medians, on how many items A is lower, and the two-sided Wilcoxon
signed-rank p-value. A difference of a point or two in RRA@15 over 100 items is often within
the item-to-item spread; this says whether it is.

``--subsets apple,fox`` compares the real photo sets subset by subset instead: the RRA@15 of
``A/<set>_seed<k>`` against ``B/<set>_seed<k>`` for every seed k both have (the same random
subset of photos and sampling seed), with means, on how many subsets A is higher and lower, and
the Wilcoxon p over the paired subset figures (ties dropped). The subsets of one photo set
overlap, so this p is a guide, not an exact test.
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


def _subset_rra(run: Path, name: str) -> dict[int, float]:
    out = {}
    for path in sorted(run.glob(f"{name}_seed*/metrics.json")):
        seed = int(path.parent.name.rsplit("_seed", 1)[1])
        rows = [r for r in json.loads(path.read_text())["results"]
                if r["protocol"] == "posediffusion" and r["selection"] == "first"]
        if len(rows) != 1:
            raise ValueError(f"{path}: {len(rows)} first-hypothesis rows; pass one-method runs")
        out[seed] = float(rows[0]["mean"]["RRA@15"])
    return out


def compare_subsets(a: Path, b: Path, sets: list[str]) -> str:
    rows = []
    for name in sets:
        ra, rb = _subset_rra(a, name), _subset_rra(b, name)
        seeds = sorted(set(ra) & set(rb))
        if not seeds:
            raise ValueError(f"set {name!r}: {a} and {b} share no subset ({name}_seed*)")
        x = np.array([ra[k] for k in seeds])
        y = np.array([rb[k] for k in seeds])
        p = wilcoxon(x, y).pvalue if np.any(x != y) else 1.0
        rows.append(f"| {name} | {len(seeds)} | {x.mean():.1f} / {y.mean():.1f} | "
                    f"{(x > y).sum()} | {(x < y).sum()} | {p:.2g} |")
    head = (f"A = {a.name}, B = {b.name}: RRA@15 of the first hypothesis per random subset "
            "(seeds both have), mean A / mean B, subsets where A is higher / lower, Wilcoxon "
            "signed-rank p (two-sided, ties dropped; the subsets overlap, so a guide).\n\n"
            "| set | subsets | RRA@15: means | A higher | A lower | p |\n"
            "|---|---:|---:|---:|---:|---:|")
    return head + "\n" + "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--sets", default="heldout,proc,re10k,v1")
    ap.add_argument("--subsets", default="",
                    help="real photo sets compared subset by subset (e.g. apple,fox) instead")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.subsets:
        text = compare_subsets(args.a, args.b, [s for s in args.subsets.split(",") if s])
    else:
        text = compare(args.a, args.b, [s for s in args.sets.split(",") if s])
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
