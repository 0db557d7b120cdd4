"""``quacamfm-sfm`` through the catalog and ``predict``: on a small rendered scene with known
cameras every camera is posed by geometry and the exports and the viewer carry each camera's
provenance; a blank photo is placed by the flow and marked so."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from PIL import Image
from sfm_scene import render_views, write_photo_folder
from tiny_run import untrained_run

from quacamfm.app.predict import predict_folder
from quacamfm.data.photos import PhotoFolder
from quacamfm.methods import build_predictor

pytest.importorskip("pycolmap", reason='needs the colmap extra: pip install "quacamfm[colmap]"')
HW = (240, 320)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """5 rendered photos of a textured cube with their true cameras (transforms.json), plus a
    blank sixth photo; and an untrained tiny flow checkpoint."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("sfm_method")
    images, _, R, t, f = render_views(5, hw=HW, span_deg=40.0)
    folder = root / "photos"
    write_photo_folder(folder, images, R, t, f, HW)
    return folder, untrained_run(root / "run"), R


def _rel_rot_err_deg(R_pred, R_true):
    out = []
    for a in range(len(R_true)):
        for b in range(a + 1, len(R_true)):
            M = (R_pred[b] @ R_pred[a].T).T @ (R_true[b] @ R_true[a].T)
            out.append(np.degrees(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1))))
    return max(out)


def test_sfm_method_poses_every_camera_by_geometry(scene):
    folder, ckpt, R_true = scene
    pred = build_predictor(f"quacamfm-sfm:{ckpt},matcher=sift,flow_k=2")
    item = PhotoFolder(folder, image_size=pred.image_size)[0]
    p = pred.predict(item, 1, torch.Generator().manual_seed(0))
    assert p.valid.all()
    info = p.extra["cameras_info"]
    assert [d["provenance"] for d in info] == ["geometry"] * 5
    assert all(d["inliers"] > 0 and d["points3D"] > 0 for d in info)
    assert _rel_rot_err_deg(p.R_cam_from_world[0].double().numpy(), R_true) < 2.0
    assert np.asarray(p.extra["focal_px"]).shape == (5, 2)


def test_flow_at_prior_scale_zero_is_drawn_once(scene):
    """At prior scale 0 the flow's draws coincide, so the prior is one draw (no spread that
    would read as certainty); at any other scale it is the consensus of flow_k."""
    _, ckpt, _ = scene
    assert build_predictor(f"quacamfm-sfm:{ckpt},flow_k=4").flow_k == 4
    assert build_predictor(f"quacamfm-sfm:{ckpt},flow_k=4", prior_scale=0.5).flow_k == 4
    zero = build_predictor(f"quacamfm-sfm:{ckpt},flow_k=4", prior_scale=0.0)
    assert zero.flow_k == 1 and zero.config["flow_k"] == 1
    assert zero.config["flow"]["prior_scale"] == 0.0
    # its K answers are copies of one reconstruction, not coinciding flow draws: predict's
    # warning about those is for a flow model sampled K times (its inner flow, here)
    assert not zero.coinciding_draws(4) and zero.inner.coinciding_draws(4)


def test_predict_at_prior_scale_zero_warns_only_for_a_flow_sampled_k_times(scene, tmp_path):
    folder, ckpt, _ = scene
    kw = dict(checkpoint=ckpt, progress=False, write_figures=False, hypotheses=2,
              prior_scale=0.0)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="--prior-scale")
        predict_folder(folder, tmp_path / "sfm", **kw,
                       methods=["quacamfm-sfm:" + str(ckpt) + ",matcher=sift"])
    facts = json.loads((tmp_path / "sfm" / "cameras.json").read_text())["prediction"]
    assert "no uncertainty" not in facts["uncertainty_deg"]
    # the same photos with the flow itself: its two draws coincide, and the user is told
    with pytest.warns(UserWarning, match=r"--prior-scale 0 with 2 hypotheses.*\(quacamfm\)"):
        predict_folder(folder, tmp_path / "flow", **kw, methods=["quacamfm"])
    facts = json.loads((tmp_path / "flow" / "cameras.json").read_text())["prediction"]
    assert "this spread is no uncertainty" in facts["uncertainty_deg"]


def test_predict_exports_provenance_and_marks_a_flow_camera(scene, tmp_path):
    folder, ckpt, _ = scene
    photos = tmp_path / "photos"
    (photos / "images").mkdir(parents=True)
    for f in (folder / "images").iterdir():
        (photos / "images" / f.name).write_bytes(f.read_bytes())
    Image.fromarray(np.full((*HW, 3), 128, np.uint8)).save(photos / "images" / "view9.png")
    out = tmp_path / "out"
    res = predict_folder(photos, out, checkpoint=ckpt, progress=False, write_figures=False,
                         methods=["quacamfm-sfm:" + str(ckpt) + ",matcher=sift,flow_k=2"])
    assert res.runs[0].posed.all()  # every camera gets a pose
    cams = json.loads((out / "cameras.json").read_text())["cameras"]
    prov = {c["name"]: c["info"]["provenance"] for c in cams}
    assert prov["view9.png"] == "flow"  # no match at all: placed by the flow, and marked
    assert [prov[f"view{k}.png"] for k in range(5)] == ["geometry"] * 5
    html = (out / "viewer.html").read_text()
    data = json.loads(html.split('id="viewer-data">')[1].split("</script>")[0])
    shown = {c["name"]: c["info"]["prov"] for c in data["cameras"]}
    assert shown == prov  # the viewer marks the same provenance
    facts = json.loads((out / "prediction.json").read_text())["methods"][0]["facts"]
    assert facts["provenance_counts"]["flow"] == 1
