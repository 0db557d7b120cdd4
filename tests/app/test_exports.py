"""The export writers carry each camera's facts (``NamedCameras.info``) into cameras.json and the
viewer page, and leave both as they were without them."""

from __future__ import annotations

import json

import numpy as np
import torch
from PIL import Image

from quacamfm.app import exports
from quacamfm.geometry.cameras import Cameras
from quacamfm.io import NamedCameras

NAMES = ["p0.jpg", "p1.jpg", "p2.jpg"]
INFO = [{"provenance": "geometry", "inliers": 88, "reproj_px": 0.7},
        {"provenance": "flow", "spread_deg": 9.0}, {"provenance": "geometry"}]


def _named(info=None) -> NamedCameras:
    f64 = torch.float64
    t = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.2], [0.0, 1.0, 0.4]], dtype=f64)
    cams = Cameras(torch.eye(3, dtype=f64).expand(3, 3, 3).clone(), t,
                   torch.full((3, 2), 60.0, dtype=f64), torch.tensor([[32.0, 24.0]] * 3),
                   torch.tensor([[48.0, 64.0]] * 3, dtype=f64))
    return NamedCameras(NAMES, cams, info=info)


def _payload(html: str) -> dict:
    return json.loads(html.split('id="viewer-data">')[1].split("</script>")[0])


def _write(tmp_path, named):
    paths = []
    for i, nm in enumerate(NAMES):
        Image.fromarray(np.full((48, 64, 3), 40 * i, np.uint8)).save(tmp_path / nm)
        paths.append(tmp_path / nm)
    out = tmp_path / ("with" if named.info else "without")
    out.mkdir()
    run = exports.ViewerRun("m", named.cameras.R_cam_from_world[None],
                            named.cameras.t_cam_from_world[None])
    exports.write_viewer_page(out, named, [run], paths, None, None, "t", [])
    exports.write_cameras_json(out, named, {"method": "m"})
    return _payload((out / "viewer.html").read_text()), json.loads((out / "cameras.json")
                                                                   .read_text())


def test_info_reaches_the_viewer_and_cameras_json(tmp_path):
    data, cams = _write(tmp_path, _named(INFO))
    assert [c["info"]["prov"] for c in data["cameras"]] == ["geometry", "flow", "geometry"]
    assert "88 inliers" in data["cameras"][0]["info"]["facts"]
    assert [c["info"] for c in cams["cameras"]] == INFO
    data0, cams0 = _write(tmp_path, _named())
    assert all("info" not in c for c in data0["cameras"] + cams0["cameras"])
