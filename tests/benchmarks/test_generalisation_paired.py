"""The item-by-item and subset-by-subset pairings of ``benchmarks/generalisation_paired.py``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def _write_run(root: Path, rra: list[float], hypotheses: int, frames: int = 10) -> Path:
    for seed, value in enumerate(rra):
        folder = root / f"apple_seed{seed}"
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text(json.dumps({
            "methods": ["M"],
            "config": {"dataset": "co3d:apple", "frames": frames, "num_hypotheses": hypotheses,
                       "steps": 30, "solver": "euler", "dataset_options": {}},
            "results": [{"protocol": "posediffusion", "selection": "first", "method": "M",
                         "mean": {"RRA@15": value}}],
        }))
    return root


def test_subsets_pair_by_seed(paired, tmp_path):
    a = _write_run(tmp_path / "a", [20.0, 30.0, 40.0], 1)
    b = _write_run(tmp_path / "b", [10.0, 30.0, 20.0], 1)
    row = paired.compare_subsets(a, b, ["apple"]).splitlines()[-1]
    assert row.startswith("| apple | 3 | 30.0 / 20.0 | 2 | 0 |")


def test_different_hypothesis_counts_refused_unless_asked(paired, tmp_path):
    a = _write_run(tmp_path / "a", [20.0, 30.0], 6)
    b = _write_run(tmp_path / "b", [10.0, 30.0], 1)
    with pytest.raises(ValueError, match="num_hypotheses"):
        paired.compare_subsets(a, b, ["apple"])
    row = paired.compare_subsets(a, b, ["apple"], any_hypotheses=True).splitlines()[-1]
    assert row.startswith("| apple | 2 | 25.0 / 20.0 | 1 | 0 |")


def test_any_hypotheses_still_refuses_other_differences(paired, tmp_path):
    a = _write_run(tmp_path / "a", [20.0], 6, frames=10)
    b = _write_run(tmp_path / "b", [10.0], 1, frames=20)
    with pytest.raises(ValueError, match="frames"):
        paired.compare_subsets(a, b, ["apple"], any_hypotheses=True)


def _write_items(root: Path, rot: list[float], hypotheses: int = 1, frames: int = 10) -> Path:
    """``root/heldout/metrics.json`` with one sample per rotation error (translation 2x)."""
    (root / "heldout").mkdir(parents=True)
    (root / "heldout" / "metrics.json").write_text(json.dumps({
        "methods": ["M"],
        "config": {"dataset": "synthetic:x:unseen", "frames": [frames],
                   "num_hypotheses": hypotheses, "steps": 30, "solver": "euler",
                   "dataset_options": {}},
        "samples": [{"index": i, "sequence": f"s{i}", "method": "M",
                     "mean_rot_err_deg_first": r, "mean_trans_err_deg_first": 2 * r}
                    for i, r in enumerate(rot)],
    }))
    return root


def test_items_pair_by_index_and_sequence(paired, tmp_path):
    a = _write_items(tmp_path / "a", [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    b = _write_items(tmp_path / "b", [2.0, 3.0, 4.0, 5.0, 6.0, 1.0])
    row = paired.compare(a, b, ["heldout"]).splitlines()[-1]
    assert row.startswith("| heldout | 6 | 3.5 / 3.5 | 5 |")


def test_items_of_runs_evaluated_differently_are_refused(paired, tmp_path):
    a = _write_items(tmp_path / "a", [1.0, 2.0], frames=10)
    b = _write_items(tmp_path / "b", [2.0, 3.0], frames=20)
    with pytest.raises(ValueError, match="frames"):
        paired.compare(a, b, ["heldout"])
    with pytest.raises(ValueError, match="frames"):
        paired.compare(a, b, ["heldout"], any_hypotheses=True)


def test_items_of_a_consensus_need_any_hypotheses(paired, tmp_path):
    a = _write_items(tmp_path / "a", [1.0, 2.0, 3.0], hypotheses=6)
    b = _write_items(tmp_path / "b", [2.0, 3.0, 4.0], hypotheses=1)
    with pytest.raises(ValueError, match="num_hypotheses"):
        paired.compare(a, b, ["heldout"])
    row = paired.compare(a, b, ["heldout"], any_hypotheses=True).splitlines()[-1]
    assert row.startswith("| heldout | 3 | 2.0 / 3.0 | 3 |")


def test_items_of_another_split_are_refused(paired, tmp_path):
    """A validation-split run does not pair with a test-split one; a run written before eval
    recorded its split counts as the test split."""
    a = _write_items(tmp_path / "a", [1.0, 2.0, 3.0])
    b = _write_items(tmp_path / "b", [2.0, 3.0, 4.0])
    path = b / "heldout" / "metrics.json"
    d = json.loads(path.read_text())
    d["config"]["split"] = "test"
    path.write_text(json.dumps(d))
    assert paired.compare(a, b, ["heldout"]).splitlines()[-1].startswith("| heldout | 3 |")
    d["config"]["split"] = "val"
    path.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="split"):
        paired.compare(a, b, ["heldout"])


def _record(root: Path, field: str, values: list[float]) -> None:
    """Give the samples of ``root/heldout/metrics.json`` a per-item figure ``field``."""
    path = root / "heldout" / "metrics.json"
    d = json.loads(path.read_text())
    for smp, v in zip(d["samples"], values):
        smp[field] = v
    path.write_text(json.dumps(d))


def test_per_item_rra_and_rta_lines_when_both_runs_recorded_them(paired, tmp_path):
    a = _write_items(tmp_path / "a", [1.0, 2.0, 3.0, 4.0])
    b = _write_items(tmp_path / "b", [2.0, 3.0, 4.0, 5.0])
    assert "per-item RRA@15" not in paired.compare(a, b, ["heldout"])  # older results: no line
    _record(a, "rra15_first", [100.0, 50.0, 80.0, 90.0])
    _record(b, "rra15_first", [50.0, 50.0, 40.0, 60.0])
    line = paired.compare(a, b, ["heldout"]).splitlines()[-1]
    assert line.startswith("- heldout: per-item RRA@15")
    assert "mean 80.0 / 50.0, A higher on 3 items and lower on 0" in line
    assert "RTA@15" not in paired.compare(a, b, ["heldout"])  # only where both recorded it
    _record(a, "rta15_first", [0.0, 10.0, 20.0, 30.0])
    _record(b, "rta15_first", [10.0, 10.0, 40.0, 50.0])
    lines = paired.compare(a, b, ["heldout"]).splitlines()
    assert lines[-2].startswith("- heldout: per-item RRA@15")
    assert lines[-1].startswith("- heldout: per-item RTA@15")
    assert "mean 15.0 / 27.5, A higher on 0 items and lower on 3" in lines[-1]
