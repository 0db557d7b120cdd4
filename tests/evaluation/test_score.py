"""``quacamfm score``: matching by name, failures for missing / NaN cameras, CLI end to end."""

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.cli.main import main
from quacamfm.evaluation.score import format_table, match_by_name, score_named
from quacamfm.geometry.cameras import Cameras
from quacamfm.io import NamedCameras, write_cameras


def _named(names, seed, spin_deg=None):
    n = len(names)
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=rng).as_matrix()
    C = rng.normal(size=(n, 3)) * 2.0
    if spin_deg is not None:  # spin camera 1 about its optical axis, centre fixed
        R[1] = Rotation.from_euler("z", spin_deg, degrees=True).as_matrix() @ R[1]
    t = -np.einsum("nij,nj->ni", R, C)
    f = torch.full((n, 2), 500.0, dtype=torch.float64)
    p = torch.full((n, 2), 320.0, dtype=torch.float64)
    hw = torch.tensor([[480.0, 640.0]] * n, dtype=torch.float64)
    return NamedCameras(list(names), Cameras(torch.tensor(R), torch.tensor(t), f, p, hw))


NAMES = [f"frame{i:03d}.jpg" for i in range(5)]


def test_identical_and_reordered_prediction_scores_100():
    gt = _named(NAMES, 0)
    perm = [3, 0, 4, 1, 2]
    pred = gt.subset([NAMES[k] for k in perm])
    res = score_named(pred, gt)
    assert res["num_matched"] == 5 and res["warnings"] == []
    assert all(v == pytest.approx(100.0) for v in res["posediffusion"]["metrics"].values())
    assert all(v == pytest.approx(100.0) for v in res["relpose"]["metrics"].values())
    assert res["posediffusion"]["num_pairs"] == 10 and res["relpose"]["num_pairs"] == 20
    assert "RRA@15" in format_table(res) and "CamCentreAcc@0.1" in format_table(res)


def test_spun_camera_known_errors_by_name():
    names = ["a.png", "b.png", "c.png"]
    gt, pred = _named(names, 1), _named(names, 1, spin_deg=20.0)
    res = score_named(pred, gt, protocol="posediffusion")
    errs = {(p["i"], p["j"]): p["rot_err_deg"] for p in res["posediffusion"]["pairs"]}
    assert errs[("a.png", "b.png")] == pytest.approx(20.0)
    assert errs[("a.png", "c.png")] == pytest.approx(0.0, abs=1e-6)
    assert errs[("b.png", "c.png")] == pytest.approx(20.0)
    assert res["posediffusion"]["metrics"]["RRA@15"] == pytest.approx(100 / 3)
    assert "relpose" not in res


def test_missing_camera_counts_as_failure_and_unknown_is_ignored():
    gt = _named(NAMES, 2)
    full = score_named(gt, gt)
    pred = gt.subset(NAMES[:4])  # frame004 missing
    extra = _named(["other.jpg"], 3)
    pred = NamedCameras(pred.names + extra.names,
                        Cameras.cat([pred.cameras, extra.cameras]))
    res = score_named(pred, gt)
    assert res["missing"] == ["frame004.jpg"] and res["unknown"] == ["other.jpg"]
    assert len(res["warnings"]) == 2
    pd = res["posediffusion"]["metrics"]
    # 4 of the 10 pairs touch the missing camera -> worst case
    assert pd["RRA@30"] == pytest.approx(60.0) and pd["AUC@30"] == pytest.approx(60.0)
    assert pd["RRA@30"] < full["posediffusion"]["metrics"]["RRA@30"]
    rp = res["relpose"]
    assert rp["metrics"]["CamCentreAcc@0.1"] == pytest.approx(80.0)
    assert rp["centre_err"]["frame004.jpg"] is None
    assert rp["metrics"]["RotAcc@15"] == pytest.approx(100 * 12 / 20)


def test_nan_pose_counts_as_failure():
    gt = _named(NAMES, 4)
    R = gt.cameras.R_cam_from_world.clone()
    R[0] = float("nan")
    c = gt.cameras
    pred = NamedCameras(list(NAMES), Cameras(R, c.t_cam_from_world, c.focal_px, c.principal_px,
                                             c.image_hw))
    res = score_named(pred, gt)
    assert res["bad"] == ["frame000.jpg"] and res["num_matched"] == 4
    assert res["posediffusion"]["metrics"]["RRA@5"] == pytest.approx(60.0)
    # a non-rotation is a failure too, not a crash
    R[0] = 2.0 * torch.eye(3, dtype=torch.float64)
    pred.cameras.R_cam_from_world = R
    assert match_by_name(pred, gt)["bad"] == ["frame000.jpg"]


def test_single_camera_and_no_overlap_score_zero():
    gt1 = _named(["only.jpg"], 5)
    res = score_named(gt1, gt1)
    assert any("1 camera" in w for w in res["warnings"])
    assert all(v == 0.0 for v in res["posediffusion"]["metrics"].values())
    assert all(v == 0.0 for v in res["relpose"]["metrics"].values())
    gt = _named(NAMES, 6)
    other = _named(["x.jpg", "y.jpg"], 7)
    res = score_named(other, gt)
    assert res["num_matched"] == 0 and any("no overlap" in w for w in res["warnings"])
    assert all(v == 0.0 for v in res["posediffusion"]["metrics"].values())
    assert res["relpose"]["metrics"]["CamCentreAcc@0.1"] == 0.0
    # one matched camera: still no pair of predictions
    res = score_named(gt.subset(NAMES[:1]), gt)
    assert res["posediffusion"]["metrics"]["RRA@30"] == 0.0


def test_duplicate_and_bad_ground_truth_raise():
    gt = _named(NAMES, 8)
    c = gt.cameras
    t = c.t_cam_from_world.clone()
    t[2] = float("inf")
    bad_gt = NamedCameras(list(NAMES), Cameras(c.R_cam_from_world, t, c.focal_px,
                                               c.principal_px, c.image_hw))
    with pytest.raises(ValueError, match="frame002.jpg"):
        score_named(gt, bad_gt)
    with pytest.raises(ValueError, match="unknown protocol"):
        score_named(gt, gt, protocol="nope")


def test_cli_end_to_end(tmp_path, capsys):
    gt = _named(NAMES, 9)
    pred = _named(NAMES, 9, spin_deg=20.0).subset(NAMES[:4])
    gt_path = write_cameras(tmp_path / "gt_model", gt)  # COLMAP text model
    pred_path = write_cameras(tmp_path / "pred.json", pred)  # project JSON
    out = tmp_path / "score.json"
    rc = main(["score", str(pred_path), str(gt_path), "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "PoseDiffusion" in text and "RelPose" in text and "frame004.jpg" in text
    res = json.loads(out.read_text())
    assert res["missing"] == ["frame004.jpg"]
    errs = {(p["i"], p["j"]): p["rot_err_deg"] for p in res["posediffusion"]["pairs"]}
    assert errs[("frame000.jpg", "frame001.jpg")] == pytest.approx(20.0, abs=1e-4)
    assert errs[("frame000.jpg", "frame002.jpg")] == pytest.approx(0.0, abs=1e-4)
    assert errs[("frame003.jpg", "frame004.jpg")] == 180.0
    # pairs: 4 with the missing camera, 3 with the spun one (20 deg) -> 3/10 below 15 deg
    assert res["posediffusion"]["metrics"]["RRA@15"] == pytest.approx(30.0)
    rc = main(["score", str(tmp_path / "absent.json"), str(gt_path)])
    assert rc == 2
    assert "absent.json" in capsys.readouterr().err
