"""Inference-time benchmark (the paper's inference-time table).

For each method and frame count ``N`` the benchmark builds one item of ``N`` random images
(``S x S``, ``S`` = the method's crop size, default 224) with random ground-truth poses, runs
one warm-up prediction, then ``repeats`` timed predictions and reports medians of:

* ``wall_s``: the whole ``predict`` call (CUDA synchronised on GPU);
* ``backbone_s`` / ``flow_s``: the predictor's own split (image encoder vs ODE steps);
* ``per_step_ms``: ``flow_s / steps``;
* ``floor_s``: one backbone pass on the N images plus ``steps`` velocity passes on the K
  hypotheses, each timed in isolation (:meth:`Predictor.floor_parts`), and ``wall_s /
  floor_s`` (how much the sampler loop adds over its irreducible parts); ``None`` for methods
  without a backbone/velocity split;
* peak memory: on CUDA ``torch.cuda.max_memory_allocated`` (reset before the timed runs,
  ``memory_kind = "cuda_max_allocated"``); on CPU the **process peak RSS**
  (``resource.getrusage(RUSAGE_SELF).ru_maxrss``, ``memory_kind = "process_peak_rss"``),
  which is monotonic over the process lifetime, so it bounds but does not isolate one run.

Timings are never used by tests (only the structure and consistency of the table).
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.geometry.quaternion import quat_to_rotmat
from quacamfm.inference.predictor import Predictor, Timer
from quacamfm.methods import build_predictor
from quacamfm.utils import atomic_write_json, atomic_write_text

from .runner import parse_frames

__all__ = ["bench_item", "peak_memory_mib", "run_bench", "bench_table", "bench_paper_table",
           "write_bench"]


def bench_item(num_frames: int, image_size: int, generator: torch.Generator) -> dict[str, Any]:
    """A synthetic item: random images ``(N, 3, S, S)`` in [0, 1], random canonical poses
    (uniform rotations, Gaussian translations; frame 0 is the identity) and crop intrinsics
    (focal length S, NDC 2, principal point at the centre: a focal-conditioned model needs
    them)."""
    n, s = int(num_frames), int(image_size)
    images = torch.rand((n, 3, s, s), generator=generator)
    q = torch.randn((n, 4), generator=generator)
    q = q / q.norm(dim=-1, keepdim=True)
    q[0] = torch.tensor([0.0, 0.0, 0.0, 1.0])
    t = torch.randn((n, 3), generator=generator)
    t[0] = 0.0
    return {"images": images, "R_cam_from_world": quat_to_rotmat(q), "t_cam_from_world": t,
            "focal_px": torch.full((n, 2), float(s)),
            "principal_px": torch.full((n, 2), s / 2.0),
            "image_hw": torch.full((n, 2), float(s)),
            "category": "bench", "sequence": "bench",
            "frame_keys": [f"bench/bench/{i}" for i in range(n)]}


def peak_memory_mib(device: torch.device) -> tuple[float, str]:
    """``(MiB, kind)``: CUDA max allocated since the last reset, or the process peak RSS."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20, "cuda_max_allocated"
    import resource

    # Linux reports ru_maxrss in KiB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, "process_peak_rss"


def _median(vals: list[float]) -> float | None:
    vals = [v for v in vals if v is not None]
    return float(statistics.median(vals)) if vals else None


def _bench_one(pred: Predictor, n: int, k: int, repeats: int, seed: int) -> dict[str, Any]:
    g = torch.Generator().manual_seed(int(seed) + n)
    item = bench_item(n, pred.image_size or 224, g)
    dev = pred.device
    pred.predict(item, k, torch.Generator().manual_seed(seed))  # warm-up
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    walls, parts = [], {"backbone": [], "flow": [], "total": []}
    for r in range(repeats):
        gen = torch.Generator().manual_seed(int(seed) + 1 + r)
        timer = Timer(dev)  # CUDA synchronised before and after
        with timer.section("wall"):
            out = pred.predict(item, k, gen)
        walls.append(timer.parts["wall"])
        for p in parts:
            parts[p].append(out.extra.get(f"time_{p}_s"))
    mem, mem_kind = peak_memory_mib(dev)
    steps = getattr(pred, "steps", None)
    row: dict[str, Any] = {
        "method": pred.name, "num_frames": n, "num_hypotheses": k, "steps": steps,
        "repeats": repeats, "device": str(dev), "wall_s": _median(walls),
        "backbone_s": _median(parts["backbone"]), "flow_s": _median(parts["flow"]),
        "predict_total_s": _median(parts["total"]), "peak_mem_mib": mem,
        "memory_kind": mem_kind}
    row["per_step_ms"] = (1000.0 * row["flow_s"] / steps
                          if steps and row["flow_s"] is not None else None)
    floors = []
    for r in range(repeats):
        f = pred.floor_parts(item, k, torch.Generator().manual_seed(int(seed) + 100 + r))
        if f is None:
            break
        floors.append(f)
    if floors:
        row["floor_backbone_s"] = _median([f["backbone_s"] for f in floors])
        row["floor_velocity_s"] = _median([f["velocity_s"] for f in floors])
        row["floor_s"] = row["floor_backbone_s"] + int(floors[0]["steps"]) * row[
            "floor_velocity_s"]
        row["actual_over_floor"] = row["wall_s"] / row["floor_s"] if row["floor_s"] > 0 else None
    else:
        row |= {"floor_backbone_s": None, "floor_velocity_s": None, "floor_s": None,
                "actual_over_floor": None}
    return row


def run_bench(
    methods: Sequence[str | Predictor],
    frames: str | Sequence[int] = (5, 10, 20),
    num_hypotheses: int = 1,
    steps: int = 30,
    solver: str = DEFAULT_SOLVER,
    repeats: int = 5,
    device: str = "cpu",
    seed: int = 0,
) -> dict[str, Any]:
    """Benchmark each method at each N (module docstring). Returns ``{"config", "rows"}``."""
    if int(repeats) < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    if int(num_hypotheses) < 1:
        raise ValueError(f"num_hypotheses must be >= 1, got {num_hypotheses}")
    ns = parse_frames(list(frames) if not isinstance(frames, str) else frames)
    if not methods:
        raise ValueError("no methods to benchmark")
    preds = [build_predictor(m, device=device, steps=steps, solver=solver) for m in methods]
    rows = [_bench_one(p, n, int(num_hypotheses), int(repeats), int(seed))
            for p in preds for n in ns]
    return {"format": "quacamfm-bench/1",
            "config": {"frames": ns, "num_hypotheses": int(num_hypotheses), "steps": int(steps),
                       "solver": solver, "repeats": int(repeats), "device": str(device),
                       "torch_threads": torch.get_num_threads()},
            "rows": rows}


def _f(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v * scale:.{digits}f}"


def bench_table(bench: dict[str, Any]) -> str:
    """Detailed Markdown table, one row per method and N."""
    kind = {r["memory_kind"] for r in bench["rows"]}
    mem = "peak RSS (MiB)" if kind == {"process_peak_rss"} else "peak mem (MiB)"
    lines = ["| Method | N | wall (s) | backbone (s) | flow (s) | per step (ms) | floor (s) | "
             f"actual/floor | {mem} |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in bench["rows"]:
        lines.append(f"| {r['method']} | {r['num_frames']} | {_f(r['wall_s'])} | "
                     f"{_f(r['backbone_s'])} | {_f(r['flow_s'])} | {_f(r['per_step_ms'], 1, 2)} | "
                     f"{_f(r['floor_s'])} | {_f(r['actual_over_floor'], 1, 2)} | "
                     f"{_f(r['peak_mem_mib'], 1, 0)} |")
    return "\n".join(lines)


def bench_paper_table(bench: dict[str, Any]) -> str:
    """The paper's shape: rows = methods, columns = wall seconds at each N."""
    ns = bench["config"]["frames"]
    methods = list(dict.fromkeys(r["method"] for r in bench["rows"]))
    lines = ["| Method | " + " | ".join(f"{n} frames" for n in ns) + " |",
             "|---|" + "---:|" * len(ns)]
    for m in methods:
        by_n = {r["num_frames"]: r["wall_s"] for r in bench["rows"] if r["method"] == m}
        lines.append(f"| {m} | " + " | ".join(_f(by_n.get(n)) for n in ns) + " |")
    return "\n".join(lines)


def write_bench(bench: dict[str, Any], out_dir: str | Path) -> dict[str, str]:
    """Write ``bench.json`` and ``bench.md`` under ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = bench["config"]
    md = (f"# Inference time ({cfg['device']}, K = {cfg['num_hypotheses']}, {cfg['steps']} "
          f"{cfg['solver']} steps, median of {cfg['repeats']} after a warm-up)\n\n"
          f"{bench_paper_table(bench)}\n\n{bench_table(bench)}\n")
    atomic_write_json(out / "bench.json", bench)
    atomic_write_text(out / "bench.md", md)
    return {"bench_json": str(out / "bench.json"), "bench_md": str(out / "bench.md")}
