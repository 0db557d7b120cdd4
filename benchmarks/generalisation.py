"""Generalisation table of the flow models (issue 17): in-distribution, held-out renderer style,
the other renderer, RealEstate10K-format walk-throughs and real photos, one run per data set.

    PYTHONPATH=src python benchmarks/generalisation.py --out out/gen \
        --method New=quacamfm:runs/v2_main \
        --method Old=quacamfm:src/quacamfm/assets/quacamfm_cpu.pt \
        [--proc data/synth_proc] [--v1 data/synth_v1] [--real /work/shared/data/real] \
        [--heldout2 data/synth_proc_s1] \
        [--frames 10] [--draws 5] [--max-sequences 20] [--sets proc,heldout,re10k,v1,apple,fox]

Every data set runs ``quacamfm eval`` once with all methods (the same test items and seeds for
every method; PoseDiffusion protocol, first hypothesis, 30 Euler steps unless ``--extra``
says otherwise). Real photo sets (``apple``: ``co3d_apple``, ``fox``) are scored on ``--draws``
random subsets of ``--frames`` photos (``--seed`` 0..draws-1: the subset and the sampling seed),
averaged over the draws. They are a check, never used for training or tuning. Results:
``OUT/<set>/metrics.json`` (one eval each) and ``OUT/summary.md`` / ``OUT/summary.json`` (over
every set folder in ``OUT``, also those of an earlier or parallel run into the same ``OUT``).
A finished set is not run again. ``heldout2`` is a second, independent draw of the held-out
style (``quacamfm synth data/synth_proc_s1 --preset proc --seed 1 --categories heldout_object
--num-sequences 200``, ``docs/generalisation/fresh_heldout.md``); score it with
``--max-sequences 200`` (all of it; the option applies to every synthetic set of the call).
``generalisation.py report DIR... --out OUT`` merges the
results of earlier runs (e.g. one per method) into one table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

METRICS = ("RRA@15", "RTA@15", "AUC@30")


def _eval(methods: list[str], data: str, out: Path, frames: int, seed: int, extra: list[str],
          max_sequences: int | None, min_frames: int | None) -> dict[str, dict[str, float]]:
    if not (out / "metrics.json").is_file():
        cmd = [sys.executable, "-m", "quacamfm", "eval", "--data", data, "--frames", str(frames),
               "--seed", str(seed), "--protocol", "posediffusion", "--no-plots", "--out", str(out)]
        for m in methods:
            cmd += ["--method", m]
        if max_sequences:
            cmd += ["--max-sequences", str(max_sequences)]
        if min_frames:
            cmd += ["--min-frames", str(min_frames)]
        cmd += extra
        print("+", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
    res = json.loads((out / "metrics.json").read_text())
    table: dict[str, dict[str, float]] = {}
    for row in res["results"]:
        if row["protocol"] == "posediffusion" and row["selection"] == "first":
            table[row["method"]] = {k: float(row["mean"][k]) for k in METRICS}
            table[row["method"]]["items"] = int(row["num_samples"])
    timing = res.get("timing") or {}
    for name, t in (timing.items() if isinstance(timing, dict) else []):
        if name in table and isinstance(t, dict):
            for key in ("seconds_per_item", "median_s", "mean_s"):
                if key in t:
                    table[name]["s_per_item"] = float(t[key])
                    break
    return table


def _read(out: Path) -> dict[str, dict[str, float]]:
    return _eval([], "", out, 0, 0, [], None, None)


def _table(summary: dict[str, dict], sets: list[str], methods: list[str], frames: int) -> str:
    lines = ["| method | " + " | ".join(f"{s} RRA@15 / RTA@15 / AUC@30" for s in sets) + " |",
             "|---|" + "---:|" * len(sets)]
    for m in methods:
        cells = []
        for s in sets:
            r = summary.get(s, {}).get(m)
            cells.append("-" if r is None else " / ".join(f"{r[k]:.1f}" for k in METRICS))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    items = ", ".join(f"{s}: {next(iter(summary[s].values()))['items']}" for s in sets
                      if summary.get(s))
    lines += ["", f"Items per set (real photos: draws): {items}. {frames} frames, first "
              "hypothesis, PoseDiffusion protocol."]
    return "\n".join(lines)


def report(dirs: list[Path], out: Path, frames: int) -> None:
    """Merge the per-set results of several earlier runs of this script (one method each or
    several) into ``out/summary.md`` / ``summary.json``."""
    summary: dict[str, dict] = {}
    methods: list[str] = []
    order = ("proc", "heldout", "heldout2", "v21test", "v22test", "re10k", "v1", "apple", "fox")
    for d in dirs:
        for sub in sorted(p for p in d.iterdir() if (p / "metrics.json").is_file()):
            name, _, seed = sub.name.partition("_seed")
            table = _read(sub)
            for m, r in table.items():
                if m not in methods:
                    methods.append(m)
                acc = summary.setdefault(name, {}).setdefault(m, {"_draws": []})
                acc["_draws"].append(r)
    for name in summary:
        for acc in summary[name].values():
            draws = acc.pop("_draws")
            for k in METRICS:
                acc[k] = sum(r[k] for r in draws) / len(draws)
            acc["items"] = len(draws) if len(draws) > 1 else draws[0]["items"]
    sets = [s for s in order if s in summary]
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    text = _table(summary, sets, methods, frames)
    (out / "summary.md").write_text(text + "\n")
    print(text)


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "report":
        ap = argparse.ArgumentParser(description="merge earlier results")
        ap.add_argument("report")
        ap.add_argument("dirs", nargs="+", type=Path)
        ap.add_argument("--out", type=Path, required=True)
        ap.add_argument("--frames", type=int, default=10)
        a = ap.parse_args()
        report(a.dirs, a.out, a.frames)
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--method", action="append", required=True)
    ap.add_argument("--proc", default="data/synth_proc")
    ap.add_argument("--v1", default="data/synth_v1")
    ap.add_argument("--real", default="/work/shared/data/real")
    ap.add_argument("--heldout2", default="data/synth_proc_s1",
                    help="root of the second held-out draw (set heldout2)")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--max-sequences", type=int, default=20)
    ap.add_argument("--sets", default="proc,heldout,re10k,v1,apple,fox")
    ap.add_argument("--extra", nargs=argparse.REMAINDER, default=[],
                    help="further `quacamfm eval` arguments (e.g. --steps 10 --solver heun)")
    args = ap.parse_args()
    sets = args.sets.split(",")
    specs = {
        "proc": (f"synthetic:{args.proc}:seen", None),
        "heldout": (f"synthetic:{args.proc}:unseen", None),
        "heldout2": (f"synthetic:{args.heldout2}:unseen", None),
        "re10k": (f"re10k:{Path(args.proc) / 're10k'}", None),
        "v1": (f"synthetic:{args.v1}:seen", None),
    }
    for name in sets:
        if name in specs:
            data, mf = specs[name]
            _eval(args.method, data, args.out / name, args.frames, 0, args.extra,
                  args.max_sequences, mf)
            continue
        folder = {"apple": "co3d_apple", "fox": "fox"}[name]
        for s in range(args.draws):
            _eval(args.method, f"photos:{Path(args.real) / folder / 'images'}",
                  args.out / f"{name}_seed{s}", args.frames, s, args.extra, None, None)
    # the summary covers every set folder in OUT, so that runs that share OUT (one per group of
    # sets, side by side) do not overwrite each other's rows: the last to finish writes them all
    report([args.out], args.out, args.frames)


if __name__ == "__main__":
    main()
