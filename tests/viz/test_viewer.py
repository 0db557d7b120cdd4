"""The offline viewer (real headless chromium: loads without error, draws, the time slider moves
the cameras), its similarity alignment of the ground truth, and the PNG figures."""

from __future__ import annotations

import re

import numpy as np
import pytest
import roma
import torch
from PIL import Image
from scene_helpers import CHROMIUM, canvas_pixels, chromium_run, flow, intrinsics, orbit, thumbs

from quacamfm.viz.figures import frustum_lines, plot_frustums, plot_trajectory
from quacamfm.viz.viewer import (
    align_to_prediction,
    camera_colors,
    render_viewer_html,
    viewer_data,
    write_viewer,
)

torch.set_num_threads(1)


def test_align_to_prediction_recovers_a_similarity():
    R_gt, t_gt = orbit(5)
    Q = roma.rotvec_to_rotmat(torch.tensor([0.3, -1.1, 0.4], dtype=torch.float64))
    s, b = 0.37, torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    # the same cameras in another world frame: x_pred = s Q x_gt + b
    C_gt = -(R_gt.transpose(-1, -2) @ t_gt[..., None])[..., 0]
    R_pred = R_gt @ Q.T
    C_pred = s * C_gt @ Q.T + b
    t_pred = -(R_pred @ C_pred[..., None])[..., 0]
    R_al, t_al, s_fit = align_to_prediction(R_gt, t_gt, R_pred, t_pred)
    assert s_fit == pytest.approx(s, rel=1e-9)
    torch.testing.assert_close(R_al, R_pred, atol=1e-9, rtol=0)
    torch.testing.assert_close(t_al, t_pred, atol=1e-9, rtol=0)
    # in the page, the ground truth of each view is aligned to that view's method
    f, p, hw = intrinsics(5)
    data = viewer_data(list("abcde"), {"one": {"R": R_gt, "t": 2 * t_gt},
                                       "two": {"R": R_pred, "t": t_pred}}, f, p, hw,
                       gt=(R_gt, t_gt))
    np.testing.assert_allclose(data["methods"][1]["gt"]["C"], C_pred.numpy(), atol=1e-4)
    np.testing.assert_allclose(data["methods"][0]["gt"]["C"], 2 * C_gt.numpy(), atol=1e-4)


def test_page_is_self_contained_and_validates_input():
    n = 3
    R, t = flow(n, steps=4)
    f, p, hw = intrinsics(n)
    data = viewer_data([f"a{i}.jpg" for i in range(n)], {"quacamfm": {"R": R, "t": t}}, f, p,
                       hw, thumbs(n), gt=orbit(n), title="x</script><b>")
    html = render_viewer_html(data)
    assert html.count("<script") == 2  # the JSON data and the inline code, no src=
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert "https://" not in html and "http://" not in html
    assert "x</script>" not in html  # the payload cannot close the script element
    assert len(data["methods"][0]["times"]) == 5 and data["gt"] is not None
    assert camera_colors(n) == [c["color"] for c in data["cameras"]]
    with pytest.raises(ValueError, match="focal_px"):
        viewer_data(["a", "b", "c"], {"m": {"R": R, "t": t}}, f[:2], p, hw)
    with pytest.raises(ValueError, match="NaN"):
        viewer_data(["a", "b", "c"], {"m": {"R": R, "t": t * float("nan")}}, f, p, hw)
    with pytest.raises(ValueError, match="R must be"):
        viewer_data(["a", "b"], {"m": {"R": R, "t": t}}, f[:2], p[:2], hw[:2])


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed "
                    "(apt-get install -y chromium)")
def test_viewer_in_headless_chromium(tmp_path):
    n = 6
    R, t = flow(n, steps=12)
    f, p, hw = intrinsics(n)
    page = write_viewer(tmp_path / "viewer.html", [f"img{i}.jpg" for i in range(n)],
                        {"QuacamFM": {"R": R, "t": t}, "QuacamFM-lerp": {"R": R, "t": 0.8 * t}},
                        f, p, hw, thumbs(n), gt=orbit(n), uncertainty_deg=torch.rand(n))
    url = page.resolve().as_uri()
    dom = chromium_run(["--dump-dom"], tmp_path / "ud0", url + "#t=1")
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-status="ok"' in body, body
    assert 'data-drawn="6,6"' in body, body  # every frustum of both methods drawn
    assert 'data-t="1.000"' in body
    shots = {}
    for tv in ("0", "1"):
        shot = tmp_path / f"t{tv}.png"
        chromium_run(["--window-size=1000,700", f"--screenshot={shot}"], tmp_path / f"ud{tv}s",
                  url + f"#t={tv}")
        shots[tv] = canvas_pixels(shot)
    for tv, img in shots.items():
        ink = (np.abs(img - 255).sum(-1) > 60).mean()
        assert ink > 0.01, f"canvas nearly blank at t={tv} ({ink:.4f} of pixels drawn)"
    changed = (np.abs(shots["0"] - shots["1"]).sum(-1) > 60).mean()
    assert changed > 0.01, f"moving the slider from t=0 to t=1 changed {changed:.4f} of pixels"
    # the error flag can fail: an undecodable thumbnail is reported, not hidden
    bad = thumbs(n)
    bad[2] = "data:image/jpeg;base64,AAAA"
    page2 = write_viewer(tmp_path / "bad.html", [f"img{i}.jpg" for i in range(n)],
                         {"QuacamFM": {"R": R, "t": t}}, f, p, hw, bad)
    dom = chromium_run(["--dump-dom"], tmp_path / "ud2", page2.resolve().as_uri())
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-status="error: cannot decode the thumbnail of img2.jpg"' in body, body


def test_frustum_lines_hand_computed():
    R = torch.eye(3, dtype=torch.float64)[None]
    t = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)  # centre at (0, 0, -1)
    segs = frustum_lines(R, t, [[1.0, 1.0]], [[0.5, 0.5]], [[1.0, 1.0]], depth=2.0)
    corners = np.array([[-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64)
    np.testing.assert_allclose(segs[0, :4, 0], np.tile([0, 0, -1], (4, 1)))
    np.testing.assert_allclose(segs[0, :4, 1], corners)
    np.testing.assert_allclose(segs[0, 4:, 0], corners)
    np.testing.assert_allclose(segs[0, 4:, 1], np.roll(corners, -1, axis=0))


def test_png_figures(tmp_path):
    n = 4
    R, t = flow(n, steps=5)
    f, p, hw = intrinsics(n)
    a = plot_frustums(tmp_path / "f.png", R[-1], t[-1], f, p, hw, gt=orbit(n))
    b = plot_trajectory(tmp_path / "t.png", R, t)
    for path in (a, b):
        img = np.asarray(Image.open(path).convert("RGB"))
        assert img.shape[0] > 300 and img.shape[1] > 600
        coloured = (img.max(-1).astype(int) - img.min(-1)) > 80  # saturated camera colours
        assert coloured.mean() > 0.002, path
    with pytest.raises(ValueError, match="R_traj"):
        plot_trajectory(tmp_path / "x.png", R[0], t[0])
    assert not (tmp_path / "x.png").exists()
