"""Generalisation table of the flow models (issue 17): in-distribution, held-out renderer style,
the other renderer, RealEstate10K-format walk-throughs and real photos, one run per data set.

    PYTHONPATH=src python benchmarks/generalisation.py --out out/gen \
        --method New=quacamfm:runs/cpu_v2 --method Old=quacamfm:src/quacamfm/assets/quacamfm_cpu.pt \
        [--proc data/synth_proc] [--v1 data/synth_v1] [--real /work/shared/data/real] \
        [--frames 10] [--draws 5] [--max-sequences 20] [--sets proc,heldout,re10k,v1,apple,fox]

Every data set runs ``quacamfm eval`` once with all methods (the same test items and seeds for
every method; PoseDiffusion protocol, first hypothesis, 30 Euler steps unless ``--extra``
says otherwise). Real photo sets (``apple``: ``co3d_apple``, ``fox``) are scored on ``--draws``
random subsets of ``--frames`` photos (``--seed`` 0..draws-1: the subset and the sampling seed),
averaged over the draws. They are a check, never used for training or tuning. Results:
``OUT/<set>/metrics.json`` (one eval each) and ``OUT/summary.md`` / ``OUT/summary.json``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

METRICS = ("RRA@15", "RTA@15", "AUC@30")


def _label(spec: str) -> str:
    return spec.split("=", 1)[0] if "=" in spec.split(":", 1)[0] else spec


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--method", action="append", required=True)
    ap.add_argument("--proc", default="data/synth_proc")
    ap.add_argument("--v1", default="data/synth_v1")
    ap.add_argument("--real", default="/work/shared/data/real")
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
        "re10k": (f"re10k:{Path(args.proc) / 're10k'}", None),
        "v1": (f"synthetic:{args.v1}:seen", None),
    }
    summary: dict[str, dict] = {}
    for name in sets:
        if name in specs:
            data, mf = specs[name]
            summary[name] = _eval(args.method, data, args.out / name, args.frames, 0, args.extra,
                                  args.max_sequences, mf)
            continue
        folder = {"apple": "co3d_apple", "fox": "fox"}[name]
        draws = [
            _eval(args.method, f"photos:{Path(args.real) / folder / 'images'}",
                  args.out / f"{name}_seed{s}", args.frames, s, args.extra, None, None)
            for s in range(args.draws)
        ]
        summary[name] = {
            m: {k: sum(d[m][k] for d in draws) / len(draws) for k in METRICS}
            | {"items": len(draws)}
            for m in draws[0]
        }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    methods = [_label(m) for m in args.method]
    lines = ["| method | " + " | ".join(f"{s} RRA@15 / RTA@15 / AUC@30" for s in sets) + " |",
             "|---|" + "---:|" * len(sets)]
    for m in methods:
        cells = []
        for s in sets:
            r = summary[s].get(m)
            cells.append("-" if r is None else " / ".join(f"{r[k]:.1f}" for k in METRICS))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    items = ", ".join(f"{s}: {next(iter(summary[s].values()))['items']}" for s in sets)
    lines += ["", f"Items per set (real photos: draws): {items}. {args.frames} frames, first "
              "hypothesis, PoseDiffusion protocol."]
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
