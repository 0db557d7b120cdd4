"""Per-camera provenance and confidence in the viewer: the payload carries and words the facts,
bad facts are refused naming the value, and the page shows them in headless chromium (badges,
legend, a different drawing of a camera placed by the flow)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from scene_helpers import CHROMIUM, canvas_pixels, chromium_run, flow, intrinsics, orbit, thumbs

from quacamfm.viz.camera_info import GLOSSARY, camera_info_payload
from quacamfm.viz.viewer import render_viewer_html, viewer_data, write_viewer

NAMES = ["a.jpg", "b.jpg", "c.jpg"]
INFO = [{"provenance": "geometry", "inliers": np.int64(412), "matches": 530,
         "reproj_px": torch.tensor(0.8412, dtype=torch.float64)},
        {"provenance": "flow", "spread_deg": 3.21, "reproj_px": float("nan")},
        {"inliers": 7, "note": "weak", "score": 0.123456}]


def _data(**kw):
    R, t = orbit(3)
    f, p, hw = intrinsics(3)
    return viewer_data(NAMES, {"m": {"R": R, "t": t}}, f, p, hw, **kw)


def test_payload_carries_the_worded_facts():
    cams = _data(cameras_info=INFO)["cameras"]
    assert [c["info"]["prov"] for c in cams] == ["geometry", "flow", None]
    assert cams[0]["info"]["facts"] == ["registered by geometry", "412/530 inliers",
                                        "reproj. 0.84 px"]
    assert cams[1]["info"]["facts"] == ["placed by the flow", "spread 3.2\u00b0"]  # NaN: unknown
    assert cams[2]["info"]["facts"] == ["7 inliers", "note: weak", "score: 0.1235"]
    assert _data(cameras_info=INFO)["glossary"] == GLOSSARY
    json.dumps(_data(cameras_info=INFO), allow_nan=False)  # the page's encoding
    # without facts the payload is what it was: no info, no glossary
    plain = _data()
    assert "glossary" not in plain and all("info" not in c for c in plain["cameras"])
    assert camera_info_payload(None, NAMES) is None
    assert _data(cameras_info=[{}, {}, {}])["cameras"][0]["info"] == {"prov": None, "facts": []}


@pytest.mark.parametrize("info, match", [
    (INFO[:2], "list of 3 dicts"),
    ([{}, {}, {}, {}], "list of 3 dicts"),
    ([{}, {"provenance": "colmap"}, {}], r"'b\.jpg'.*unknown provenance 'colmap'"),
    ([{}, {}, {"provenance": "Geometry"}], "unknown provenance 'Geometry'"),
    ([{"inliers": -3}, {}, {}], "'inliers' must be a non-negative integer, got -3"),
    ([{"matches": 2.5}, {}, {}], "'matches' must be a non-negative integer, got 2.5"),
    ([{"inliers": True}, {}, {}], "'inliers' must be a non-negative integer, got True"),
    ([{}, {"reproj_px": "low"}, {}], "'reproj_px' must be a non-negative number, got 'low'"),
    ([{}, {"spread_deg": float("inf")}, {}], "infinite"),
    ([{}, "flow", {}], "info must be a dict, got str 'flow'"),
    ([{}, {}, {"x": object()}], "is not a JSON value"),
])
def test_bad_facts_name_the_value(info, match):
    with pytest.raises(ValueError, match=match):
        _data(cameras_info=info)


SWEEP = """<script>
setTimeout(() => {
  const c = document.querySelector(".view canvas"), tip = document.querySelector(".tip");
  const r = c.getBoundingClientRect(), seen = new Set();
  for (let y = 0; y < r.height; y += 4) for (let x = 0; x < r.width; x += 4) {
    c.dispatchEvent(new PointerEvent("pointermove", {clientX: r.left + x, clientY: r.top + y}));
    if (!tip.hidden) seen.add(tip.textContent);
  }
  const out = document.createElement("pre");
  out.id = "tips"; out.textContent = JSON.stringify([...seen]);
  document.body.appendChild(out);
}, 500);
</script>"""


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed "
                    "(apt-get install -y chromium)")
def test_provenance_in_headless_chromium(tmp_path):
    n = 4
    R, t = flow(n, steps=6)
    f, p, hw = intrinsics(n)
    names = [f"img{i}.jpg" for i in range(n)]
    args = (names, {"QuacamFM": {"R": R, "t": t}}, f, p, hw, thumbs(n))
    info = [{"provenance": "geometry", "inliers": 100 + i, "reproj_px": 0.5} for i in range(3)]
    info.append({"provenance": "flow", "spread_deg": 12.0})
    pages = {
        "none": write_viewer(tmp_path / "none.html", *args, gt=orbit(n)),
        "mixed": write_viewer(tmp_path / "mixed.html", *args, gt=orbit(n), cameras_info=info),
        "flow": write_viewer(tmp_path / "flow.html", *args, gt=orbit(n),
                             cameras_info=[{"provenance": "flow"}] * n),
    }
    dom = chromium_run(["--dump-dom"], tmp_path / "ud", pages["mixed"].resolve().as_uri())
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-status="ok"' in body and 'data-drawn="4"' in body, body
    assert 'data-provenance="geometry:3,flow:1"' in body, body
    assert dom.count('class="badge geometry"') == 3 and dom.count('class="badge flow"') == 1
    assert dom.count('class="thumb flow"') == 1
    assert "102 inliers" in dom and "reproj. 0.50 px" in dom and "spread 12.0\u00b0" in dom
    assert re.search(r'<div id="legend">[^<]*<span class="mark geometry">', dom), "legend hidden"
    # pointing at a camera shows its facts (a sweep of synthetic pointer moves over the canvas)
    sweep = pages["mixed"].with_name("sweep.html")
    sweep.write_text(pages["mixed"].read_text().replace("</body>", SWEEP + "</body>"))
    dom = chromium_run(["--dump-dom"], tmp_path / "ud1", sweep.resolve().as_uri())
    tips = json.loads(re.search(r"<pre id=\"tips\">([^<]*)</pre>", dom).group(1))
    assert "img3.jpg\nplaced by the flow\nspread 12.0\u00b0" in tips, tips
    assert "img0.jpg\nregistered by geometry\n100 inliers\nreproj. 0.50 px" in tips, tips
    dom0 = chromium_run(["--dump-dom"], tmp_path / "ud0", pages["none"].resolve().as_uri())
    body0 = re.search(r"<body[^>]*>", dom0).group(0)
    assert 'data-status="ok"' in body0 and "data-provenance" not in body0, body0
    assert '<div id="legend" hidden=""></div>' in dom0 and 'class="badge' not in dom0
    # a camera placed by the flow is drawn differently (dotted, hollow marker, faded photo)
    shots = {}
    for k in ("none", "flow"):
        png = tmp_path / f"{k}.png"
        chromium_run(["--window-size=1000,700", f"--screenshot={png}"], tmp_path / f"ud{k}",
                  pages[k].resolve().as_uri() + "#trail=0")
        shots[k] = canvas_pixels(png)
    changed = (np.abs(shots["none"] - shots["flow"]).sum(-1) > 60).mean()
    assert changed > 0.002, f"provenance 'flow' changed {changed:.4f} of the canvas pixels"


def test_page_with_facts_stays_offline():
    html = render_viewer_html(_data(cameras_info=INFO))
    assert "http://" not in html and "https://" not in html and html.count("<script") == 2
