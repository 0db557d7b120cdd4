"""Paired comparison of two methods of the generalisation table (issue 17), item by item.

    python benchmarks/generalisation_paired.py out/gen_abl/Frame16k out/gen_abl/Old \
        [--sets heldout,proc,re10k,v1] [--out docs/generalisation/paired_frame16k_old.md]
    python benchmarks/generalisation_paired.py out/gen_x20/A out/gen_x20/B --subsets apple,fox

Reads ``A/<set>/metrics.json`` and ``B/<set>/metrics.json`` (written by
``benchmarks/generalisation.py``: the same test items and seeds for every method) and compares,
on the items both have, the per-item mean rotation and translation-direction errors of the
first hypothesis: medians, on how many items A is lower, and the two-sided Wilcoxon
signed-rank p-value; and, where both runs recorded them (evaluations since `rra15_first` and
`rta15_first` were added to the samples), the per-item RRA@15 and RTA@15 (the share of the
item's pairs within 15 degrees), the figures the tables average. A difference of a point or
two in RRA@15 over 100 items is often within the item-to-item spread; this says whether it is.
Runs evaluated differently (data, frames, steps, solver, dataset options) are refused, since
their items would pair silently by index.

``--subsets apple,fox`` compares the real photo sets subset by subset instead: the RRA@15 of
``A/<set>_seed<k>`` against ``B/<set>_seed<k>`` for every seed k both have (the same random
subset of photos and sampling seed), with means, on how many subsets A is higher and lower, and
the Wilcoxon and sign-flip p over the paired subset figures; runs evaluated differently
(data, frames, steps, ``--focal-guess``, ...) are refused. The subsets of one photo set overlap,
so these p are a guide, not exact tests. In both modes, runs with different numbers of
hypotheses are refused too, unless ``--any-hypotheses`` says that the first hypothesis of each
is what is compared (e.g. a consensus of 6 against a single draw of the same checkpoint).

A run folder that evaluated several methods together (one ``quacamfm eval`` with several
``--method``) is read with ``--label-a`` / ``--label-b``, the table labels to compare; A and B
may then be the same folder.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np
from scipy.stats import wilcoxon


def _method(path: Path, d: dict, label: str | None) -> str:
    """The method of ``d`` to read: its only one, or ``label`` (which it must hold)."""
    methods = list(d["methods"])
    if label is None:
        if len(methods) != 1:
            raise ValueError(f"{path}: holds {len(methods)} methods ({methods}); pass one-method "
                             "runs or name one with --label-a / --label-b")
        return methods[0]
    if label not in methods:
        raise ValueError(f"{path}: no method {label!r} (it holds {methods})")
    return label


#: config entries two runs must share to be paired (the seed is a subset's own, or only the
#: sampling noise of a synthetic item, which pairing by item keeps fair)
_PAIRED_CONFIG = ("dataset", "split", "frames", "num_hypotheses", "steps", "solver",
                  "dataset_options")


def _paired_keys(any_hypotheses: bool) -> tuple[str, ...]:
    """The config entries that must agree; ``any_hypotheses`` drops the number of hypotheses
    (the first hypothesis of each run is compared)."""
    return tuple(k for k in _PAIRED_CONFIG if not (any_hypotheses and k == "num_hypotheses"))


#: config entries that results written before eval recorded them hold implicitly
_CONFIG_DEFAULTS = {"split": "test"}


def _wilcoxon_p(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of paired ``x``, ``y``; 1 when they are identical."""
    return float(wilcoxon(x, y).pvalue) if np.any(x != y) else 1.0


def _check_alike(what: str, a: Path, b: Path, cfg_a: dict, cfg_b: dict,
                 keys: tuple[str, ...]) -> None:
    """Refuse to pair two runs whose configs differ in ``keys``, naming the entries."""
    va = {k: cfg_a.get(k, _CONFIG_DEFAULTS.get(k)) for k in keys}
    vb = {k: cfg_b.get(k, _CONFIG_DEFAULTS.get(k)) for k in keys}
    diff = {k: (va[k], vb[k]) for k in keys if va[k] != vb[k]}
    if diff:
        raise ValueError(f"{what}: {a} and {b} were not evaluated alike ({diff}); they cannot "
                         "be paired")


def _errors(run: Path, name: str, label: str | None = None
            ) -> tuple[str, dict, dict[tuple[int, str], tuple[float, float, float | None,
                                                               float | None]]]:
    """``(method, config, {(index, sequence): (rotation, translation error, RRA@15,
    RTA@15)})`` of the first hypothesis in ``run/<name>/metrics.json`` (the item's RRA@15 and
    RTA@15 are None in results written before eval recorded them)."""
    path = run / name / "metrics.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no results of set {name!r} for {run}")
    d = json.loads(path.read_text())
    method = _method(path, d, label)
    return method, d["config"], {(s["index"], s["sequence"]): (s["mean_rot_err_deg_first"],
                                                               s["mean_trans_err_deg_first"],
                                                               s.get("rra15_first"),
                                                               s.get("rta15_first"))
                                 for s in d["samples"] if s.get("method", method) == method}


#: per-item threshold figures the samples may record: (tuple index, label, description)
_ITEM_FIGURES = ((2, "RRA@15", "the item's pairs within 15 degrees in rotation"),
                 (3, "RTA@15", "within 15 degrees in translation direction"))


def _item_lines(name: str, keys: list, ea: dict, eb: dict) -> list[str]:
    """Per-item RRA@15 and RTA@15 (percent of an item's pairs within 15 degrees) of A against
    B, each where both runs recorded it: means, items where A is higher / lower, Wilcoxon p."""
    lines = []
    for j, label, what in _ITEM_FIGURES:
        if any(ea[k][j] is None or eb[k][j] is None for k in keys):
            continue
        x = np.array([ea[k][j] for k in keys])
        y = np.array([eb[k][j] for k in keys])
        p = _wilcoxon_p(x, y)
        lines.append(f"- {name}: per-item {label} ({what}), mean {x.mean():.1f} / "
                     f"{y.mean():.1f}, A higher on {(x > y).sum()} items and lower on "
                     f"{(x < y).sum()}, Wilcoxon p = {p:.2g}")
    return lines


def compare(a: Path, b: Path, sets: list[str], label_a: str | None = None,
            label_b: str | None = None, any_hypotheses: bool = False) -> str:
    """The item-by-item table; runs evaluated differently (data, frames, steps, ...) are
    refused, and so are different numbers of hypotheses unless ``any_hypotheses``."""
    rows, notes = [], []
    for name in sets:
        la, ca, ea = _errors(a, name, label_a)
        lb, cb, eb = _errors(b, name, label_b)
        _check_alike(f"set {name!r}", a, b, ca, cb, _paired_keys(any_hypotheses))
        keys = sorted(set(ea) & set(eb))
        if not keys:
            raise ValueError(f"set {name!r}: {a} and {b} share no test item")
        cells = [name, str(len(keys))]
        for j in (0, 1):
            x = np.array([ea[k][j] for k in keys])
            y = np.array([eb[k][j] for k in keys])
            p = _wilcoxon_p(x, y)
            cells.append(f"{np.median(x):.1f} / {np.median(y):.1f} | {(x < y).sum()} | {p:.2g}")
        rows.append("| " + " | ".join(cells) + " |")
        notes.extend(_item_lines(name, keys, ea, eb))
    head = (f"A = {la}, B = {lb}: per-item mean errors of the first hypothesis (degrees), "
            "median A / median B, items where A is lower, Wilcoxon signed-rank p (two-sided).\n\n"
            "| set | items | rotation: medians | A lower | p | translation: medians | A lower "
            "| p |\n|---|---:|---:|---:|---:|---:|---:|---:|")
    return head + "\n" + "\n".join(rows) + ("\n\n" + "\n".join(notes) if notes else "")


def _subset_rra(run: Path, name: str, label: str | None = None
                ) -> dict[int, tuple[float, dict]]:
    """``{seed: (RRA@15, config)}`` of ``run/<name>_seed<k>/metrics.json``: the first hypothesis
    of its single method (or of ``label``) at the PoseDiffusion protocol."""
    out = {}
    for path in sorted(run.glob(f"{name}_seed*/metrics.json")):
        m = re.fullmatch(rf"{re.escape(name)}_seed(\d+)", path.parent.name)
        if m is None:
            continue  # e.g. a stray copy, apple_seed3_old
        d = json.loads(path.read_text())
        method = _method(path, d, label)
        rows = [r for r in d["results"] if r["protocol"] == "posediffusion"
                and r["selection"] == "first" and r.get("method", method) == method]
        if len(rows) != 1:
            raise ValueError(f"{path}: {len(rows)} first-hypothesis rows (one frame count "
                             "expected)")
        out[int(m.group(1))] = (float(rows[0]["mean"]["RRA@15"]), d["config"])
    return out


def sign_flip_p(diff: np.ndarray, resamples: int = 200_000) -> float:
    """Two-sided p of the paired differences' mean under random sign flips: exact (all 2^n
    sign patterns of the nonzero differences) up to n = 20, else ``resamples`` seeded draws."""
    d = diff[diff != 0]
    n = len(d)
    if n == 0:
        return 1.0
    obs = abs(d.sum())
    if n <= 20:
        signs = 1 - 2 * ((np.arange(2 ** n)[:, None] >> np.arange(n)) & 1)
    else:
        signs = np.random.default_rng(0).choice([-1, 1], size=(resamples, n))
    return float((np.abs(signs @ d) >= obs - 1e-9).mean())


def compare_subsets(a: Path, b: Path, sets: list[str], label_a: str | None = None,
                    label_b: str | None = None, any_hypotheses: bool = False) -> str:
    """The subset-by-subset table; ``any_hypotheses`` pairs runs that drew different numbers of
    hypotheses (their first hypotheses are compared), which are refused otherwise."""
    keys = _paired_keys(any_hypotheses)
    rows = []
    for name in sets:
        ra, rb = _subset_rra(a, name, label_a), _subset_rra(b, name, label_b)
        seeds = sorted(set(ra) & set(rb))
        if not seeds:
            raise ValueError(f"set {name!r}: {a} and {b} share no subset ({name}_seed*)")
        for k in seeds:
            _check_alike(f"set {name!r}, seed {k}", a, b, ra[k][1], rb[k][1], keys)
        x = np.array([ra[k][0] for k in seeds])
        y = np.array([rb[k][0] for k in seeds])
        p = _wilcoxon_p(x, y)
        rows.append(f"| {name} | {len(seeds)} | {x.mean():.1f} / {y.mean():.1f} | "
                    f"{(x > y).sum()} | {(x < y).sum()} | {p:.2g} | {sign_flip_p(x - y):.2g} |")
    na = a.name if label_a is None else f"{label_a} ({a.name})"
    nb = b.name if label_b is None else f"{label_b} ({b.name})"
    head = (f"A = {na}, B = {nb}: RRA@15 of the first hypothesis per random subset "
            "(seeds both have), mean A / mean B, subsets where A is higher / lower, two-sided "
            "p-values of the paired subset figures: Wilcoxon signed-rank (ties dropped, normal "
            "approximation) and an exact sign-flip test of the mean difference. The subsets "
            "overlap, so both are a guide.\n\n"
            "| set | subsets | RRA@15: means | A higher | A lower | Wilcoxon p | sign-flip p |\n"
            "|---|---:|---:|---:|---:|---:|---:|")
    return head + "\n" + "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--sets", default="heldout,proc,re10k,v1")
    ap.add_argument("--subsets", default="",
                    help="real photo sets compared subset by subset (e.g. apple,fox) instead")
    ap.add_argument("--label-a", help="the method of A to read, if A holds several")
    ap.add_argument("--label-b", help="the method of B to read, if B holds several")
    ap.add_argument("--any-hypotheses", action="store_true",
                    help="pair runs that drew different numbers of hypotheses (the first "
                         "hypothesis of each is compared, e.g. a consensus against one draw)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.subsets:
        text = compare_subsets(args.a, args.b, [s for s in args.subsets.split(",") if s],
                               args.label_a, args.label_b, args.any_hypotheses)
    else:
        text = compare(args.a, args.b, [s for s in args.sets.split(",") if s],
                       args.label_a, args.label_b, args.any_hypotheses)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
