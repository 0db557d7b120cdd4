"""Where the issue-17 models stand: one row per run, RRA@15 of the first hypothesis at 10 frames,
read from the result folders that ``benchmarks/generalisation_runs.sh`` writes (nothing is run;
the Markdown table goes to standard output).

    python benchmarks/generalisation_standing.py --run Old --run MirrorArc48k ... \
        [--recipe "MirrorArc48k=MirrorArc48k,MirrorArc48kSeed1"] > standing.md

Columns (a blank where a run was not scored there):

* first draw of the held-out style (100 sequences, ``data/synth_proc``) at S = 1 / S = 0
  (``--prior-scale``; S = 1 is the paper's sampling and the default):
  ``out/prior_scale_items/RUN/heldout``, or ``out/gen_x/RUN/summary.json`` for S = 1;
* second draw (200 sequences, ``data/synth_proc_s1``) at S = 1 / S = 0: ``out/fresh/RUN/heldout2``;
* third draw (200 sequences, ``data/synth_proc_s2``, ``docs/generalisation/third_draw.md``) at
  S = 1 / S = 0: ``out/third/RUN/heldout3``;
* the version 2.2 test split (at most 25 sequences per capture type): ``out/gen_x/RUN``;
* the real photos, apple and fox, by the protocol (5 subsets of 10 photos, seeds 0-4:
  ``out/gen_x/RUN``, else subsets 0-4 of the 20) and over 20 subsets (``out/gen_x20/RUN``).

A ``--recipe NAME=RUN,RUN,...`` row is the mean over its runs (seeds) of each figure, with the
range in brackets, where every run has the figure.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

COLUMNS = ("first draw S=1", "first draw S=0", "second draw S=1", "second draw S=0",
           "third draw S=1", "third draw S=0", "v2.2 test", "apple protocol", "apple 20",
           "fox protocol", "fox 20")


def _eval_rra(folder: Path, method: str) -> float | None:
    """RRA@15 of ``method``'s first hypothesis (PoseDiffusion protocol) in an eval folder."""
    path = folder / "metrics.json"
    if not path.is_file():
        return None
    for row in json.loads(path.read_text())["results"]:
        if (row["protocol"], row["selection"]) == ("posediffusion", "first") and \
                row["method"] == method:
            return float(row["mean"]["RRA@15"])
    return None


def _summary_rra(folder: Path, label: str, key: str) -> float | None:
    path = folder / "summary.json"
    if not path.is_file():
        return None
    row = json.loads(path.read_text()).get(key, {}).get(label)
    return None if row is None else float(row["RRA@15"])


def _protocol_rra(gx: Path, g20: Path, label: str, key: str) -> float | None:
    """The protocol's figure (subsets 0-4): the run's own summary, else the mean over subsets
    0-4 of its 20-subset folders (the same evaluations, seeds 0-4)."""
    got = _summary_rra(gx, label, key)
    if got is not None:
        return got
    vals = [_eval_rra(g20 / f"{key}_seed{seed}", label) for seed in range(5)]
    return None if None in vals else sum(vals) / len(vals)


def figures(root: Path, label: str) -> dict[str, float | None]:
    """Every column of one run (``None`` where it was not scored)."""
    first = root / "prior_scale_items" / label / "heldout"
    second = root / "fresh" / label / "heldout2"
    third = root / "third" / label / "heldout3"
    gx, g20 = root / "gen_x" / label, root / "gen_x20" / label
    s1 = _eval_rra(first, f"{label} [prior_scale=1.0]")
    return {
        "first draw S=1": s1 if s1 is not None else _summary_rra(gx, label, "heldout"),
        "first draw S=0": _eval_rra(first, f"{label} [prior_scale=0.0]"),
        "second draw S=1": _eval_rra(second, f"{label} [prior_scale=1.0]"),
        "second draw S=0": _eval_rra(second, f"{label} [prior_scale=0.0]"),
        "third draw S=1": _eval_rra(third, f"{label} [prior_scale=1.0]"),
        "third draw S=0": _eval_rra(third, f"{label} [prior_scale=0.0]"),
        "v2.2 test": _summary_rra(gx, label, "v22test"),
        "apple protocol": _protocol_rra(gx, g20, label, "apple"),
        "apple 20": _summary_rra(g20, label, "apple"),
        "fox protocol": _protocol_rra(gx, g20, label, "fox"),
        "fox 20": _summary_rra(g20, label, "fox"),
    }


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:.1f}"


def table(root: Path, runs: list[str], recipes: list[tuple[str, list[str]]]) -> str:
    lines = ["| run | " + " | ".join(COLUMNS) + " |", "|---|" + "---:|" * len(COLUMNS)]
    for label in runs:
        f = figures(root, label)
        lines.append(f"| {label} | " + " | ".join(_fmt(f[c]) for c in COLUMNS) + " |")
    for name, members in recipes:
        per = [figures(root, m) for m in members]
        cells = []
        for c in COLUMNS:
            vals = [p[c] for p in per]
            if any(v is None for v in vals):
                cells.append("")
            else:
                cells.append(f"{sum(vals) / len(vals):.1f} ({min(vals):.1f}-{max(vals):.1f})")
        name = f"{name}, mean of {len(members)} seeds (range)"
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, default=Path("out"), help="the result folders' root")
    ap.add_argument("--run", action="append", default=[], help="a run's label (repeatable)")
    ap.add_argument("--recipe", action="append", default=[],
                    help="NAME=RUN,RUN,...: a row with the mean over those runs (repeatable)")
    args = ap.parse_args(argv)
    recipes = []
    for spec in args.recipe:
        name, sep, members = spec.partition("=")
        if not sep or not members:
            raise SystemExit(f"--recipe {spec!r}: expected NAME=RUN,RUN,...")
        recipes.append((name, members.split(",")))
    print(table(args.root, args.run, recipes), end="")


if __name__ == "__main__":
    main()
