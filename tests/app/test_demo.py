"""`quacamfm demo` end to end with a tiny checkpoint; clear error without any checkpoint."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from tiny_run import untrained_run

import quacamfm.app.assets as assets_mod
from quacamfm.app.demo import run_demo, write_demo_sequences
from quacamfm.cli.main import main
from quacamfm.io import read_cameras

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    return untrained_run(tmp_path_factory.mktemp("ck") / "run")


def test_demo_sequences_are_seeded_and_carry_ground_truth(tmp_path):
    a = write_demo_sequences(tmp_path / "a", num_sequences=2, num_frames=3, seed=1,
                             image_hw=(32, 40))
    b = write_demo_sequences(tmp_path / "b", num_sequences=2, num_frames=3, seed=1,
                             image_hw=(32, 40))
    assert [p.name for p in a] == [p.name for p in b] and a[0].name != a[1].name
    for x, y in zip(a, b):
        for img in sorted((x / "images").iterdir()):
            assert img.read_bytes() == (y / "images" / img.name).read_bytes()
        gt = read_cameras(x / "transforms.json")
        assert gt.names == sorted(p.name for p in (x / "images").iterdir())
        assert gt.cameras.image_hw[0].tolist() == [32.0, 40.0]


def test_demo_end_to_end_cli(ckpt, tmp_path, capsys):
    out = tmp_path / "demo_out"
    rc = main(["demo", "--out", str(out), "--checkpoint", str(ckpt), "--sequences", "2",
               "--frames", "3", "--steps", "2", "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["num_sequences"] == 2 and len(summary["sequences"]) == 2
    for row in summary["sequences"]:
        seq = out / row["sequence"]
        for f in ("viewer.html", "cameras.json", "colmap/images.txt", "transforms.json",
                  "score.json", "figures/frustums.png"):
            assert (seq / f).is_file(), (seq, f)
        assert str(seq / "viewer.html") in text
        score = json.loads((seq / "score.json").read_text())["methods"]["quacamfm"]
        assert row["quacamfm"]["posediffusion"] == score["posediffusion"]["metrics"]
    m = summary["mean"]["quacamfm"]["posediffusion"]["RRA@15"]
    rows = [r["quacamfm"]["posediffusion"]["RRA@15"] for r in summary["sequences"]]
    assert m == pytest.approx(sum(rows) / 2)
    assert "mean" in text and "RRA@15" in text
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".demo_out.")]


def test_demo_photos_folder(ckpt, tmp_path):
    (folder,) = write_demo_sequences(tmp_path / "data", num_sequences=1, num_frames=3, seed=2,
                                     image_hw=(32, 40))
    res = run_demo(tmp_path / "out", checkpoint=ckpt, photos=folder, steps=2, progress=False)
    assert (tmp_path / "out" / "viewer.html").is_file()
    assert res["score"] is not None  # the folder's transforms.json is its ground truth


def test_demo_without_any_checkpoint_is_a_clear_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(assets_mod, "ASSETS_DIR", tmp_path / "empty_assets")
    with pytest.raises(FileNotFoundError, match="no embedded checkpoint"):
        run_demo(tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    rc = main(["demo", "--out", str(tmp_path / "out2")])
    assert rc == 2 and "--checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "out2").exists()
