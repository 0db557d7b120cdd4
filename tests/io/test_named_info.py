"""``NamedCameras.info``: per-camera facts made plain JSON, kept by ``subset`` and ``validated``,
written under ``"info"`` by the project's JSON writer and read back."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from quacamfm.geometry.cameras import Cameras
from quacamfm.io import NamedCameras
from quacamfm.io.named import validated
from quacamfm.io.quacamfm_json import read_quacamfm_json, write_quacamfm_json

NAMES = ["a.jpg", "b.jpg", "c.jpg"]


def _cams(n: int = 3) -> Cameras:
    f64 = torch.float64
    t = torch.arange(3 * n, dtype=f64).reshape(n, 3)
    return Cameras(torch.eye(3, dtype=f64).expand(n, 3, 3).clone(), t,
                   torch.full((n, 2), 500.0, dtype=f64), torch.full((n, 2), 50.0, dtype=f64),
                   torch.tensor([[100.0, 120.0]] * n, dtype=f64))


def _info():
    return [{"provenance": "geometry", "inliers": np.int64(412), "matches": 530,
             "reproj_px": torch.tensor(0.84, dtype=torch.float64), "pairs": [1, 2]},
            {"provenance": "flow", "spread_deg": np.float32(3.5), "reproj_px": float("nan")},
            {}]


PLAIN = [{"provenance": "geometry", "inliers": 412, "matches": 530, "reproj_px": 0.84,
          "pairs": [1, 2]},
         {"provenance": "flow", "spread_deg": 3.5, "reproj_px": None},
         {}]


def test_info_is_plain_json_and_follows_the_cameras():
    named = NamedCameras(NAMES, _cams(), info=_info())
    assert named.info == PLAIN
    assert all(type(v) in (int, float, str, list, type(None)) for d in named.info
               for v in d.values())
    assert named.subset(["c.jpg", "a.jpg"]).info == [PLAIN[2], PLAIN[0]]
    assert validated(named, "x").info == PLAIN
    assert NamedCameras(NAMES, _cams()).info is None


def test_json_round_trip(tmp_path):
    named = NamedCameras(NAMES, _cams(), info=_info())
    path = write_quacamfm_json(tmp_path / "cameras.json", named)
    raw = json.loads(path.read_text())
    assert [c["info"] for c in raw["cameras"]] == PLAIN
    back = read_quacamfm_json(path)
    assert back.names == NAMES and back.info == PLAIN
    torch.testing.assert_close(back.cameras.t_cam_from_world, named.cameras.t_cam_from_world)
    # no info: none written, none read
    bare = write_quacamfm_json(tmp_path / "bare.json", NamedCameras(NAMES, _cams()))
    assert all("info" not in c for c in json.loads(bare.read_text())["cameras"])
    assert read_quacamfm_json(bare).info is None
    # a file where only some cameras have info: the others get {}
    del raw["cameras"][0]["info"], raw["cameras"][1]["info"]
    (tmp_path / "some.json").write_text(json.dumps(raw))
    assert read_quacamfm_json(tmp_path / "some.json").info == [{}, {}, {}]
    raw["cameras"][1]["info"] = ["geometry"]
    (tmp_path / "bad.json").write_text(json.dumps(raw))
    with pytest.raises(ValueError, match=r"bad\.json: image 'b\.jpg'.*'info' must be an object"):
        read_quacamfm_json(tmp_path / "bad.json")


@pytest.mark.parametrize("info, match", [
    ([{}, {}], "list of 3 dicts .* got 2 entries"),
    ({"a.jpg": {}}, "list of 3 dicts .* got dict"),
    ([{}, "flow", {}], r"image 'b\.jpg': info must be a dict, got str 'flow'"),
    ([{}, {}, {1: "x"}], "key 1 is not a string"),
    ([{}, {}, {"inliers": float("inf")}], r"image 'c\.jpg': info\['inliers'\]: infinite"),
    ([{}, {}, {"when": object()}], "is not a JSON value"),
])
def test_bad_info_names_the_value(info, match):
    with pytest.raises(ValueError, match=match):
        NamedCameras(NAMES, _cams(), info=info)
