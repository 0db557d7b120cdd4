"""Files and tables of an evaluation: metrics.json, metrics.csv, Markdown tables, plots.

The input is the results dict of :func:`quacamfm.evaluation.runner.run_eval`. Tables are shaped
like the paper's: rows = methods, columns = metrics (percent) at one frame count ``N``, one
table per protocol and hypothesis selection; per-category tables follow. Several result
files can be merged (:func:`merge_results`) so one command yields the comparison table.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quacamfm.utils import atomic_write_json, atomic_write_text, read_json

from .plots import plot_metrics_vs_frames
from .results import (
    METRIC_COLUMNS,
    SELECTION_TITLES,
    metric_columns,
    result_frames,
    result_protocols,
    result_selections,
)

__all__ = [
    "csv_rows",
    "markdown_table",
    "markdown_report",
    "load_results",
    "merge_results",
    "write_report",
]

CSV_FIELDS = ["method", "num_frames", "selection", "num_hypotheses", "protocol", "category",
              "num_samples", "num_pairs"]


def csv_rows(results: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per method x N x selection x protocol x category (``"mean"`` = mean over
    categories); metric columns are those of :data:`METRIC_COLUMNS`."""
    rows = []
    for r in results["results"]:
        base = {k: r[k] for k in ("method", "num_frames", "selection", "protocol")}
        base["num_hypotheses"] = r.get("num_hypotheses", "")
        for cat, vals in sorted(r["per_category"].items()):
            rows.append(base | {"category": cat, "num_samples": vals.get("num_samples", ""),
                                "num_pairs": vals.get("num_pairs", "")}
                        | {m: vals.get(m) for m in metric_columns(r["protocol"])})
        rows.append(base | {"category": "mean", "num_samples": r.get("num_samples", ""),
                            "num_pairs": sum(int(v.get("num_pairs", 0))
                                             for v in r["per_category"].values())}
                    | {m: r["mean"].get(m) for m in metric_columns(r["protocol"])})
    return rows


def _csv_text(rows: list[dict[str, Any]]) -> str:
    metric_fields = [m for cols in METRIC_COLUMNS.values() for m in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS + metric_fields, lineterminator="\n")
    w.writeheader()
    for row in rows:
        w.writerow({k: ("" if v is None else (f"{v:.4f}" if isinstance(v, float) else v))
                    for k, v in row.items()})
    return buf.getvalue()


def _fmt(v: Any) -> str:
    return "n/a" if v is None else f"{float(v):.1f}"


def markdown_table(results: dict[str, Any], protocol: str, num_frames: int,
                   selection: str = "first", category: str | None = None) -> str:
    """Markdown table, rows = methods, columns = metrics of ``protocol`` at ``num_frames``;
    ``category=None`` gives the mean over categories. Empty string if nothing matches."""
    cols = metric_columns(protocol)
    rows = [r for r in results["results"] if r["protocol"] == protocol
            and r["num_frames"] == num_frames and r["selection"] == selection]
    if category is not None:
        rows = [r for r in rows if category in r["per_category"]]
    if not rows:
        return ""
    lines = ["| Method | " + " | ".join(cols) + " |", "|---|" + "---:|" * len(cols)]
    for r in rows:
        vals = r["mean"] if category is None else r["per_category"][category]
        lines.append(f"| {r['method']} | " + " | ".join(_fmt(vals.get(c)) for c in cols) + " |")
    return "\n".join(lines)


def markdown_report(results: dict[str, Any], per_category: bool = True) -> str:
    """The whole Markdown report: main tables per protocol, N and selection, then (optionally)
    per-category tables of the first hypothesis."""
    cfg = results.get("config", {})
    k = cfg.get("num_hypotheses", "?")
    out = ["# Evaluation", "",
           f"Dataset: `{cfg.get('dataset', '?')}`; K = {k} hypotheses; seed {cfg.get('seed', '?')};"
           f" {cfg.get('steps', '?')} {cfg.get('solver', '?')} steps. Metrics in percent; pairs "
           "pooled per category, then the mean over categories.", ""]
    for proto in result_protocols(results):
        for n in result_frames(results):
            for sel in result_selections(results):
                table = markdown_table(results, proto, n, sel)
                if table:
                    out += [f"## {proto}, N = {n}, {SELECTION_TITLES.get(sel, sel)}", "", table,
                            ""]
    if per_category:
        for proto in result_protocols(results):
            for n in result_frames(results):
                cats = sorted({c for r in results["results"]
                               if r["protocol"] == proto and r["num_frames"] == n
                               for c in r["per_category"]})
                if len(cats) < 1:
                    continue
                out += [f"## Per category: {proto}, N = {n}, first hypothesis", ""]
                for cat in cats:
                    table = markdown_table(results, proto, n, "first", category=cat)
                    if table:
                        out += [f"### {cat}", "", table, ""]
    timing = results.get("timing") or []
    if timing:
        out += ["## Mean time per item (s)", "", "| Method | N | backbone | flow | total |",
                "|---|---:|---:|---:|---:|"]
        for t in timing:
            out.append(f"| {t['method']} | {t['num_frames']} | "
                       + " | ".join("n/a" if t.get(f"{p}_s_mean") is None
                                    else f"{t[f'{p}_s_mean']:.4f}"
                                    for p in ("backbone", "flow", "total")) + " |")
        out.append("")
    return "\n".join(out)


def load_results(path: str | Path) -> dict[str, Any]:
    """Read a ``metrics.json`` (or a folder holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / "metrics.json"
    res = read_json(p, "evaluation results")
    if not isinstance(res, dict) or "results" not in res:
        raise ValueError(f"{p} is not a quacamfm eval metrics.json (no 'results')")
    return res


def merge_results(parts: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Concatenate result dicts. A (method, N, selection, protocol) row seen twice keeps the
    later one. ``config`` is the first one's, with the datasets of all parts listed."""
    if not parts:
        raise ValueError("nothing to merge")
    merged: dict[tuple, dict[str, Any]] = {}
    timing: dict[tuple, dict[str, Any]] = {}
    methods: dict[str, Any] = {}
    datasets = []
    for res in parts:
        for r in res["results"]:
            merged[(r["method"], r["num_frames"], r["selection"], r["protocol"])] = r
        for t in res.get("timing", []):
            timing[(t["method"], t["num_frames"])] = t
        methods |= res.get("methods", {})
        ds = res.get("config", {}).get("dataset")
        if ds not in datasets:
            datasets.append(ds)
    cfg = dict(parts[0].get("config", {}))
    if len(datasets) > 1:
        cfg["dataset"] = " + ".join(str(d) for d in datasets)
    return {"format": "quacamfm-eval/1", "config": cfg, "methods": methods,
            "results": list(merged.values()), "timing": list(timing.values()), "samples": []}


def write_report(results: dict[str, Any], out_dir: str | Path, plots: bool = True
                 ) -> dict[str, Any]:
    """Write ``metrics.json``, ``metrics.csv``, ``tables.md`` and PNG plots (``plots/``) under
    ``out_dir`` (atomic writes). Returns ``{"metrics_json", "metrics_csv", "tables_md",
    "plots": [paths]}``."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output path exists and is not a folder: {out}")
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Any] = {"metrics_json": str(out / "metrics.json"),
                             "metrics_csv": str(out / "metrics.csv"),
                             "tables_md": str(out / "tables.md"), "plots": []}
    if plots:
        files["plots"] = [str(p) for p in plot_metrics_vs_frames(results, out / "plots")]
    atomic_write_text(out / "metrics.csv", _csv_text(csv_rows(results)))
    atomic_write_text(out / "tables.md", markdown_report(results) + "\n")
    atomic_write_json(out / "metrics.json", {k: v for k, v in results.items() if k != "files"}
                      | {"files": files})
    return files
