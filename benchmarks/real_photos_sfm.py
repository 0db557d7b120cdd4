"""Real photos: the flow alone, COLMAP and the geometry pipeline (quacamfm.sfm) on random subsets.

On the CO3D apple (20 photos, ``gt_cameras.npz``) and the fox (50 photos, ``transforms.json``)
of ``/work/shared/data/real``: subsets of N = 3, 5, 10, 20 photos, 5 draws each with fixed
seeds (the same draws for every method), scored with ``quacamfm.evaluation.score.score_named``
(PoseDiffusion protocol: all pairs; a camera a method does not pose counts as a failure).

    OMP_WAIT_POLICY=PASSIVE PYTHONPATH=src python benchmarks/real_photos_sfm.py \
        --out docs/real_photos_sfm [--methods flow,colmap,sfm-xfeat,...] [--sets apple,fox] \
        [--sizes 3,5,10,20] [--draws 5]

Methods: ``flow`` (``consensus:quacamfm:<embedded checkpoint>``, K = 8), ``guided`` (the same
with the epipolar guidance of ``quacamfm-guided``, its default matcher), ``colmap`` (the
project's COLMAP predictor: SIFT, exhaustive matching, incremental mapping), ``sfm-<matcher>``
(the geometry pipeline, no prior) and ``sfm-<matcher>+flow`` (with the flow's consensus as
prior poses); matchers ``xfeat``, ``sift``, ``aliked``, ``disk``.

Results are cached per (set, N, draw, method) in ``OUT.json`` (re-running skips finished
entries; ``--redo`` recomputes) and summarised in ``OUT.md``.

Seconds. The machine is shared (2 cores, several jobs), so every run reports process CPU
seconds (``time.process_time``, what the run itself consumed, insensitive to other jobs; all
methods run with one thread here) next to wall seconds. For ``sfm-*`` the features of a photo
and the matches of a pair are computed once and reused by every draw and by the +flow
variant (a pure speed-up of the sweep); their measured CPU seconds are added to each run that
uses them, so a run's seconds are what it would cost alone. A ``+flow`` run also includes the
flow's seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.data.photos import PhotoFolder
from quacamfm.evaluation.score import score_named
from quacamfm.geometry.cameras import Cameras
from quacamfm.io.named import NamedCameras
from quacamfm.methods import build_predictor
from quacamfm.utils import atomic_write_json, atomic_write_text

DATA = Path("/work/shared/data/real")
SETS = {"apple": DATA / "co3d_apple", "fox": DATA / "fox"}
CHECKPOINT = "src/quacamfm/assets/quacamfm_cpu.pt"
FLOW_SPEC = f"consensus:quacamfm:{CHECKPOINT}"
FLOW_K = 8
GUIDED_SPEC = f"consensus:quacamfm-guided:{CHECKPOINT}"
KEYS = ["registered", "RRA@15", "RTA@15", "AUC@30", "cpu_s", "wall_s"]


# ------------------------------------------------------------------ data and draws
def load_set(name: str, image_size: int) -> dict[str, Any]:
    folder = PhotoFolder(SETS[name], image_size=image_size)
    item = folder[0]
    names = [Path(p).name for p in item["paths"]]
    return {"item": item, "names": names, "n": len(names)}


def draw_indices(set_name: str, n_total: int, n: int, draw: int) -> list[int]:
    """Sorted indices of draw ``draw`` of ``n`` photos: numpy's default generator seeded with
    (crc32 of the set name, n, draw) -- fixed, and the same for every method."""
    seed = [zlib.crc32(set_name.encode()), int(n), int(draw)]
    rng = np.random.default_rng(seed)
    return sorted(rng.choice(n_total, size=n, replace=False).tolist())


def subset_item(item: dict[str, Any], idx: list[int]) -> dict[str, Any]:
    n = len(item["paths"])
    t = torch.tensor(idx)
    out: dict[str, Any] = {}
    for k, v in item.items():
        if isinstance(v, torch.Tensor) and v.ndim >= 1 and v.shape[0] == n:
            out[k] = v[t]
        elif isinstance(v, list) and len(v) == n:
            out[k] = [v[i] for i in idx]
        else:
            out[k] = v
    return out


def gt_named(sub: dict[str, Any]) -> NamedCameras:
    n = len(sub["paths"])
    R = sub["R_cam_from_world"].double()
    cams = Cameras(R, sub["t_cam_from_world"].double(), torch.ones(n, 2, dtype=torch.float64),
                   torch.zeros(n, 2, dtype=torch.float64), torch.ones(n, 2, dtype=torch.float64))
    return NamedCameras([Path(p).name for p in sub["paths"]], cams)


def score(sub: dict[str, Any], R: np.ndarray, t: np.ndarray, valid: np.ndarray
          ) -> dict[str, float]:
    names = [Path(p).name for p in sub["paths"]]
    keep = [k for k in range(len(names)) if valid[k]]
    m = len(keep)
    cams = Cameras(torch.as_tensor(np.asarray(R)[keep], dtype=torch.float64).reshape(m, 3, 3),
                   torch.as_tensor(np.asarray(t)[keep], dtype=torch.float64).reshape(m, 3),
                   torch.ones(m, 2, dtype=torch.float64), torch.zeros(m, 2, dtype=torch.float64),
                   torch.ones(m, 2, dtype=torch.float64))
    res = score_named(NamedCameras([names[k] for k in keep], cams), gt_named(sub),
                      protocol="posediffusion")
    met = res["posediffusion"]["metrics"]
    return {"registered": 100.0 * m / len(names), "RRA@15": met["RRA@15"],
            "RTA@15": met["RTA@15"], "AUC@30": met["AUC@30"]}


# ------------------------------------------------------------------ methods
class Clock:
    """CPU and wall seconds of a block."""

    def __enter__(self) -> Clock:
        self.c0, self.w0 = time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.cpu = time.process_time() - self.c0
        self.wall = time.perf_counter() - self.w0


_PREDICTORS: dict[str, Any] = {}


def predictor(spec: str) -> Any:
    if spec not in _PREDICTORS:
        _PREDICTORS[spec] = build_predictor(spec)
    return _PREDICTORS[spec]


def run_predictor(spec: str, k: int, sub: dict[str, Any]) -> dict[str, Any]:
    """Poses of the first (or consensus) prediction of the catalog method ``spec`` with ``k``
    hypotheses (sampling seed 0), and its measured CPU / wall seconds."""
    pred = predictor(spec)
    with Clock() as c:
        out = pred.predict(sub, num_hypotheses=k, generator=torch.Generator().manual_seed(0))
    return {"R": out.R_cam_from_world[0].double().numpy(),
            "t": out.t_cam_from_world[0].double().numpy(), "valid": out.valid[0].numpy(),
            "cpu_s": c.cpu, "wall_s": c.wall}


def run_flow(sub: dict[str, Any]) -> dict[str, Any]:
    return run_predictor(FLOW_SPEC, FLOW_K, sub)


def run_colmap(sub: dict[str, Any]) -> dict[str, Any]:
    return run_predictor("colmap", 1, sub)


def run_guided(sub: dict[str, Any]) -> dict[str, Any]:
    """The guided flow (``quacamfm-guided``, default matcher), consensus of K = FLOW_K like
    ``flow``; its matching is inside the measured seconds."""
    return run_predictor(GUIDED_SPEC, FLOW_K, sub)


METHODS = {"flow": run_flow, "guided": run_guided, "colmap": run_colmap}


def add_sfm_methods(names: list[str], cache_dir: str | None = None) -> None:
    """``sfm-<matcher>[+flow][@global]``: the pipeline with that matcher, with the flow's
    consensus as prior (``+flow``), with the global mapper (``@global``; default incremental);
    see ``real_photos_sfm_runs.py``."""
    sys.path.insert(0, str(Path(__file__).parent))
    import real_photos_sfm_runs
    from real_photos_sfm_runs import sfm_method

    if cache_dir is not None:
        real_photos_sfm_runs.CACHE_DIR = Path(cache_dir)
        real_photos_sfm_runs.CACHE_DIR.mkdir(parents=True, exist_ok=True)
    from quacamfm.sfm import SfmOptions

    for name in names:
        if not name.startswith("sfm-"):
            continue
        base, _, mapper = name[4:].partition("@")
        matcher, _, prior = base.partition("+")
        if matcher not in ("xfeat", "sift", "aliked", "disk") or prior not in ("", "flow"):
            continue
        opts = SfmOptions(mapper=mapper or "incremental")
        METHODS[name] = sfm_method(matcher, with_prior=prior == "flow", flow=run_flow,
                                   options=opts)


# ------------------------------------------------------------------ table
def summarise(results: dict[str, Any], sets: list[str], sizes: list[int], methods: list[str]
              ) -> tuple[dict[str, Any], str]:
    summary: dict[str, Any] = {}
    lines = []
    for s in sets:
        lines += [f"### {s}", "",
                  "| method | N | runs | registered % | RRA@15 | RTA@15 | AUC@30 | CPU s "
                  "| wall s |", "|---|---|---|---|---|---|---|---|---|"]
        for n in sizes:
            for m in methods:
                rows = [v for k, v in results.items()
                        if k.startswith(f"{s}/{n}/") and k.endswith(f"/{m}")]
                if not rows:
                    continue
                mean = {k: float(np.mean([r[k] for r in rows])) for k in KEYS}
                summary[f"{s}/{n}/{m}"] = mean | {"runs": len(rows)}
                lines.append(f"| {m} | {n} | {len(rows)} | {mean['registered']:.0f} | "
                             f"{mean['RRA@15']:.1f} | {mean['RTA@15']:.1f} | "
                             f"{mean['AUC@30']:.1f} | {mean['cpu_s']:.1f} | "
                             f"{mean['wall_s']:.1f} |")
        lines.append("")
    return summary, "\n".join(lines)


def readme_table(summary: dict[str, Any], sets: list[str], sizes: list[int],
                 methods: list[str], photos: dict[str, int]) -> str:
    """The README's form of the table: per set, N-major, methods in the order given."""
    lines = []
    for s in sets:
        lines += [f"**{s}** ({photos[s]} photos)", "",
                  "| N | method | draws | posed % | RRA@15 | RTA@15 | AUC@30 | CPU s | wall s |",
                  "|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
        for n in sizes:
            for m in methods:
                r = summary.get(f"{s}/{n}/{m}")
                if r is None:
                    continue
                lines.append(f"| {n} | {m} | {r['runs']} | {r['registered']:.0f} | "
                             f"{r['RRA@15']:.1f} | {r['RTA@15']:.1f} | {r['AUC@30']:.1f} | "
                             f"{r['cpu_s']:.1f} | {r['wall_s']:.1f} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/real_photos_sfm")
    ap.add_argument("--methods", default="flow,colmap")
    ap.add_argument("--sets", default="apple,fox")
    ap.add_argument("--sizes", default="3,5,10,20")
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--redo", action="store_true")
    ap.add_argument("--cache-dir", default=None,
                    help="keep features and matches (and their measured seconds) here between "
                    "runs")
    ap.add_argument("--import", dest="imports", action="append", default=[],
                    help="a results JSON of an earlier run whose runs are reused (e.g. the "
                    "slow COLMAP rows computed separately)")
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: only the table of the runs in --out and --import files")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    add_sfm_methods(methods, args.cache_dir)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; known: {sorted(METHODS)}")
    sets = [s.strip() for s in args.sets.split(",")]
    sizes = [int(x) for x in args.sizes.split(",")]
    out = Path(args.out)
    res_path = out.with_suffix(".json")
    results = json.loads(res_path.read_text()).get("runs", {}) if res_path.exists() else {}
    for extra in args.imports:
        for k, v in json.loads(Path(extra).read_text())["runs"].items():
            results.setdefault(k, v)
    image_size = int(predictor(FLOW_SPEC).image_size)
    for s in sets:
        data = load_set(s, image_size)
        for n in sizes:
            if n > data["n"]:
                continue
            seen: dict[tuple[int, ...], int] = {}
            for d in range(args.draws):
                idx = draw_indices(s, data["n"], n, d)
                first = seen.setdefault(tuple(idx), d)  # N = all photos: every draw is one
                sub = subset_item(data["item"], idx)
                for m in methods:
                    key = f"{s}/{n}/{d}/{m}"
                    if key in results and not args.redo:
                        continue
                    if first != d and f"{s}/{n}/{first}/{m}" in results:
                        results[key] = dict(results[f"{s}/{n}/{first}/{m}"], same_as=first)
                        continue
                    if args.report_only:
                        continue
                    r = METHODS[m](sub)
                    row = score(sub, r["R"], r["t"], r["valid"])
                    row |= {"cpu_s": r["cpu_s"], "wall_s": r["wall_s"],
                            "images": [data["names"][i] for i in idx]}
                    row |= {k: v for k, v in r.items() if k.startswith("info")}
                    results[key] = row
                    print(f"{key}: reg {row['registered']:.0f}% RRA@15 {row['RRA@15']:.1f} "
                          f"AUC@30 {row['AUC@30']:.1f} cpu {row['cpu_s']:.1f}s "
                          f"wall {row['wall_s']:.1f}s", flush=True)
                    atomic_write_json(res_path, {"command": " ".join(sys.argv),
                                                 "runs": results})
    all_methods = methods + sorted({k.split("/")[-1] for k in results} - set(methods))
    summary, table = summarise(results, sets, sizes, all_methods)
    if args.report_only:  # the runs stay in their own files; this one holds the summary
        atomic_write_json(res_path, {"command": " ".join(sys.argv), "sources": args.imports,
                                     "summary": summary})
    else:
        atomic_write_json(res_path, {"command": " ".join(sys.argv), "runs": results,
                                     "summary": summary})
    atomic_write_text(out.with_suffix(".table.md"), table + "\n")
    if args.report_only:
        photos = {s: load_set(s, image_size)["n"] for s in sets}
        atomic_write_text(out.with_suffix(".md"),
                          "# Real photos: the flow, the guided flow, COLMAP and quacamfm-sfm on "
                          "random subsets (see README, \"Real photos\")\n\n"
                          f"Command: `{' '.join(sys.argv)}`\n\n"
                          + readme_table(summary, sets, sizes, methods, photos))
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
