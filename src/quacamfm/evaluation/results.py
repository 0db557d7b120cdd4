"""The evaluation results dict: its metric columns and what it holds.

A results dict is what :func:`quacamfm.evaluation.runner.run_eval` returns (and ``metrics.json``
stores): rows ``{"method", "num_frames", "selection", "protocol", "mean", "per_category", ...}``.
The report (tables, CSV) and the plots read it through these helpers.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "METRIC_COLUMNS",
    "SELECTION_TITLES",
    "metric_columns",
    "result_frames",
    "result_protocols",
    "result_selections",
]

#: metric columns per protocol, in table order (the paper's main three first)
METRIC_COLUMNS: dict[str, list[str]] = {
    "posediffusion": ["RRA@15", "RTA@15", "AUC@30", "RRA@5", "RTA@5", "RRA@30", "RTA@30"],
    "relpose": ["RotAcc@15", "CamCentreAcc@0.1"],
}
#: hypothesis selection -> its title in tables, in table order
SELECTION_TITLES: dict[str, str] = {
    "first": "first hypothesis",
    "best_of_k_oracle": "best of K (ORACLE selection with ground truth)",
}


def metric_columns(protocol: str) -> list[str]:
    """The metric columns of ``protocol``; ``ValueError`` for an unknown one."""
    if protocol not in METRIC_COLUMNS:
        raise ValueError(f"unknown protocol {protocol!r} in results")
    return METRIC_COLUMNS[protocol]


def result_frames(results: dict[str, Any]) -> list[int]:
    """The frame counts ``N`` in the results, sorted."""
    return sorted({int(r["num_frames"]) for r in results["results"]})


def result_selections(results: dict[str, Any]) -> list[str]:
    """The hypothesis selections in the results, known ones first in table order."""
    have = {r["selection"] for r in results["results"]}
    return [s for s in SELECTION_TITLES if s in have] + sorted(have - set(SELECTION_TITLES))


def result_protocols(results: dict[str, Any]) -> list[str]:
    """The protocols in the results, in :data:`METRIC_COLUMNS` order."""
    have = {r["protocol"] for r in results["results"]}
    return [p for p in METRIC_COLUMNS if p in have]
