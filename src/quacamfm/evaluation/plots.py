"""Accuracy-vs-frames plots (matplotlib, Agg backend) like the paper's figures.

One PNG per protocol and metric: x = number of frames N, y = metric (percent), one solid line
per method (first hypothesis) and a dashed line per method for the oracle best-of-K selection
when present.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from quacamfm.utils import atomic_path

from .results import METRIC_COLUMNS

__all__ = ["plot_metrics_vs_frames", "plot_name"]


def plot_name(protocol: str, metric: str) -> str:
    """File name of a plot: ``"posediffusion_RRA15.png"``."""
    return f"{protocol}_{re.sub(r'[^A-Za-z0-9]+', '', metric)}.png"


def plot_metrics_vs_frames(results: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """Write one PNG per (protocol, metric) under ``out_dir``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = results["results"]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    written = []
    for proto, metrics in METRIC_COLUMNS.items():
        prow = [r for r in rows if r["protocol"] == proto]
        if not prow:
            continue
        for metric in metrics:
            fig, ax = plt.subplots(figsize=(5.0, 3.6), dpi=100)
            for ci, m in enumerate(methods):
                color = f"C{ci % 10}"
                for sel, style in (("first", "-o"), ("best_of_k_oracle", "--x")):
                    pts = sorted((r["num_frames"], r["mean"].get(metric)) for r in prow
                                 if r["method"] == m and r["selection"] == sel
                                 and r["mean"].get(metric) is not None)
                    if not pts:
                        continue
                    label = m if sel == "first" else f"{m} (best of K, oracle)"
                    ax.plot([p[0] for p in pts], [p[1] for p in pts], style, color=color,
                            label=label, markersize=4)
            ax.set_xlabel("number of frames N")
            ax.set_ylabel(f"{metric} (%)")
            ax.set_title(f"{metric} vs N ({proto})")
            ax.set_ylim(-2, 102)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(fontsize=7)
            fig.tight_layout()
            path = out / plot_name(proto, metric)
            with atomic_path(path, suffix=".png") as tmp:
                fig.savefig(tmp, format="png")
            plt.close(fig)
            written.append(path)
    return written
