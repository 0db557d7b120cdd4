"""``quacamfm bench``: table structure and consistency of the parts (never timing values)."""

from __future__ import annotations

import json

import pytest
import torch

from quacamfm.cli.main import main
from quacamfm.evaluation.bench import bench_paper_table, bench_table, run_bench, write_bench
from quacamfm.inference.model_predictor import ModelPredictor

ROW_KEYS = {"method", "num_frames", "num_hypotheses", "steps", "repeats", "device", "wall_s",
            "backbone_s", "flow_s", "predict_total_s", "per_step_ms", "floor_backbone_s",
            "floor_velocity_s", "floor_s", "actual_over_floor", "peak_mem_mib", "memory_kind"}


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def tiny_predictor():
    """An untrained tiny PoseFlowModel (timing structure only)."""
    from quacamfm.configs.model import ModelConfig
    from quacamfm.models.pose_flow import PoseFlowModel

    cfg = ModelConfig(backbone="tiny_cnn", backbone_weights="random", feature_grid=1,
                      feature_scales=(1.0,), image_size=32, d_model=32, num_layers=1,
                      num_heads=2, ffn_dim=64)
    torch.manual_seed(0)
    return ModelPredictor(PoseFlowModel(cfg), steps=4, name="tiny")


def test_bench_rows_are_complete_and_consistent(tiny_predictor):
    res = run_bench([tiny_predictor, "oracle"], frames=(3, 5), num_hypotheses=2, steps=4,
                    repeats=2)
    rows = res["rows"]
    assert [(r["method"], r["num_frames"]) for r in rows] == [
        ("tiny", 3), ("tiny", 5), ("oracle", 3), ("oracle", 5)]
    for r in rows:
        assert set(r) == ROW_KEYS
        assert r["memory_kind"] == "process_peak_rss" and r["peak_mem_mib"] > 0
        assert r["wall_s"] > 0 and r["repeats"] == 2 and r["num_hypotheses"] == 2
    for r in rows[:2]:  # the flow model: every part measured and consistent
        assert r["backbone_s"] > 0 and r["flow_s"] > 0 and r["steps"] == 4
        assert r["predict_total_s"] >= r["backbone_s"] + r["flow_s"] - 1e-12
        assert r["per_step_ms"] == pytest.approx(1000 * r["flow_s"] / 4)
        assert r["floor_backbone_s"] > 0 and r["floor_velocity_s"] > 0
        assert r["floor_s"] == pytest.approx(r["floor_backbone_s"] + 4 * r["floor_velocity_s"])
        assert r["actual_over_floor"] == pytest.approx(r["wall_s"] / r["floor_s"])
    for r in rows[2:]:  # no backbone / velocity split: no floor
        assert r["floor_s"] is None and r["actual_over_floor"] is None
        assert r["per_step_ms"] is None

    paper = bench_paper_table(res).splitlines()
    assert paper[0] == "| Method | 3 frames | 5 frames |"
    assert len(paper) == 2 + 2 and paper[2].startswith("| tiny |")
    detail = bench_table(res).splitlines()
    assert len(detail) == 2 + 4
    assert all(line.count("|") == 10 for line in detail)
    assert "n/a" in detail[-1] and "n/a" not in detail[2]


def test_bench_files_and_cli(tmp_path, capsys):
    res = run_bench(["random"], frames="2,4", repeats=1)
    files = write_bench(res, tmp_path / "b")
    assert json.loads(open(files["bench_json"]).read())["rows"] == res["rows"]
    assert "| random |" in open(files["bench_md"]).read()
    assert main(["bench", "--method", "oracle", "--frames", "2", "--repeats", "1",
                 "--out", str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "| Method | 2 frames |" in out and "| oracle |" in out
    assert (tmp_path / "c" / "bench.json").is_file()


def test_bench_bad_input(tmp_path, capsys):
    with pytest.raises(ValueError, match="repeats"):
        run_bench(["random"], repeats=0)
    with pytest.raises(ValueError, match="unknown method 'randon'"):
        run_bench(["randon"])
    with pytest.raises(FileNotFoundError, match="missing_run"):
        run_bench([f"quacamfm:{tmp_path / 'missing_run'}"])
    assert main(["bench"]) == 2
    assert "--method" in capsys.readouterr().err
