"""The standing table of ``benchmarks/generalisation_standing.py``: which folder feeds which
column, the protocol's fallback to subsets 0-4 of the 20, and the recipe means."""

from __future__ import annotations

import json
from pathlib import Path

import pytest


def _metrics(folder: Path, rows: dict[str, float]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").write_text(json.dumps({"results": [
        {"protocol": "posediffusion", "selection": "first", "method": m, "mean": {"RRA@15": v}}
        for m, v in rows.items()]}))


def _summary(folder: Path, label: str, sets: dict[str, float]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "summary.json").write_text(json.dumps(
        {k: {label: {"RRA@15": v, "items": 1}} for k, v in sets.items()}))


def _run(root: Path, label: str, base: float, with_protocol: bool) -> None:
    _metrics(root / "prior_scale_items" / label / "heldout",
             {f"{label} [prior_scale=0.0]": base + 2, f"{label} [prior_scale=1.0]": base})
    _metrics(root / "fresh" / label / "heldout2",
             {f"{label} [prior_scale=0.0]": base + 3, f"{label} [prior_scale=1.0]": base + 1})
    _metrics(root / "third" / label / "heldout3",
             {f"{label} [prior_scale=0.0]": base + 5, f"{label} [prior_scale=1.0]": base + 4})
    sets = {"v22test": base + 30}
    if with_protocol:
        sets.update(apple=base - 10, fox=base - 20)
    _summary(root / "gen_x" / label, label, sets)
    _summary(root / "gen_x20" / label, label, {"apple": base - 11, "fox": base - 21})
    for seed in range(5):  # subsets 0-4: the protocol's draws
        _metrics(root / "gen_x20" / label / f"apple_seed{seed}", {label: base - 12 + seed})
        _metrics(root / "gen_x20" / label / f"fox_seed{seed}", {label: base - 22})


def test_columns_come_from_their_folders(standing, tmp_path):
    _run(tmp_path, "A", 40.0, with_protocol=True)
    f = standing.figures(tmp_path, "A")
    assert f == {"first draw S=1": 40.0, "first draw S=0": 42.0, "second draw S=1": 41.0,
                 "second draw S=0": 43.0, "third draw S=1": 44.0, "third draw S=0": 45.0,
                 "v2.2 test": 70.0, "apple protocol": 30.0,
                 "apple 20": 29.0, "fox protocol": 20.0, "fox 20": 19.0}
    assert standing.figures(tmp_path, "missing")["second draw S=1"] is None


def test_protocol_falls_back_to_the_first_five_subsets(standing, tmp_path):
    _run(tmp_path, "B", 40.0, with_protocol=False)
    f = standing.figures(tmp_path, "B")
    assert f["apple protocol"] == pytest.approx(30.0)  # mean of 28, 29, 30, 31, 32
    assert f["fox protocol"] == pytest.approx(18.0)


def test_recipe_row_is_the_mean_with_its_range(standing, tmp_path):
    _run(tmp_path, "A", 40.0, with_protocol=True)
    _run(tmp_path, "A1", 44.0, with_protocol=True)
    text = standing.table(tmp_path, ["A"], [("R", ["A", "A1"])])
    recipe = text.splitlines()[-1]
    assert recipe.startswith("| R, mean of 2 seeds (range) | 42.0 (40.0-44.0) | 44.0 (42.0-46.0) |")
    # a figure missing from one member leaves the recipe's cell blank
    text = standing.table(tmp_path, [], [("R", ["A", "nope"])])
    cells = [c.strip() for c in text.splitlines()[-1].strip("|").split("|")]
    assert cells == ["R, mean of 2 seeds (range)"] + [""] * 11
