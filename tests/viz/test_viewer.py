"""The offline viewer (real headless chromium: loads without error, draws, the time slider moves
the cameras), its similarity alignment of the ground truth, and the PNG figures."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import roma
import torch
from PIL import Image

from quacamfm.viz.figures import frustum_lines, plot_frustums, plot_trajectory
from quacamfm.viz.viewer import (
    align_to_prediction,
    camera_colors,
    render_viewer_html,
    thumbnail_data_uri,
    viewer_data,
    write_viewer,
)

torch.set_num_threads(1)
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def orbit(n: int, radius: float = 3.0) -> tuple[torch.Tensor, torch.Tensor]:
    """n cameras on a circle above the origin (+Y down), looking at it; OpenCV cam_from_world."""
    Rs, ts = [], []
    for i in range(n):
        a = 2 * math.pi * i / n
        C = torch.tensor([radius * math.sin(a), -1.0, -radius * math.cos(a)],
                         dtype=torch.float64)
        z = -C / C.norm()
        x = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), z)
        x = x / x.norm()
        y = torch.linalg.cross(z, x)
        R = torch.stack([x, y, z])
        Rs.append(R)
        ts.append(-R @ C)
    return torch.stack(Rs), torch.stack(ts)


def flow(n: int, steps: int = 10, seed: int = 0):
    """A trajectory from random poses (t = 0) to the orbit (t = 1), geodesic in rotation."""
    R1, t1 = orbit(n)
    g = torch.Generator().manual_seed(seed)
    R0 = roma.rotvec_to_rotmat(torch.randn(n, 3, generator=g, dtype=torch.float64))
    t0 = 2 * torch.randn(n, 3, generator=g, dtype=torch.float64)
    w = roma.rotmat_to_rotvec(R0.transpose(-1, -2) @ R1)
    s = torch.linspace(0, 1, steps + 1, dtype=torch.float64)
    R = torch.stack([R0 @ roma.rotvec_to_rotmat(w * float(v)) for v in s])
    t = torch.stack([t0 * (1 - v) + t1 * v for v in s])
    return R, t


def intrinsics(n: int):
    return (torch.full((n, 2), 90.0), torch.tensor([[48.0, 36.0]] * n),
            torch.tensor([[72.0, 96.0]] * n))


def thumbs(n: int) -> list[str]:
    out = []
    for i in range(n):
        arr = np.zeros((72, 96, 3), np.uint8)
        arr[..., 0] = 30 * i
        arr[:36, :, 1] = 220
        arr[:, :48, 2] = 255
        out.append(thumbnail_data_uri(Image.fromarray(arr)))
    return out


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


def _chromium(args: list[str], tmp: Path, url: str, timeout: int = 60) -> str:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--hide-scrollbars", f"--user-data-dir={tmp}",
           "--virtual-time-budget=4000", *args, url]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise AssertionError(f"chromium failed ({r.returncode}): {r.stderr[-2000:]}")
    return r.stdout


def _canvas_pixels(png: Path) -> np.ndarray:
    img = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    return img[80:420, 10:490]  # inside the first view's canvas (window 1000 x 700)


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
    dom = _chromium(["--dump-dom"], tmp_path / "ud0", url + "#t=1")
    body = re.search(r"<body[^>]*>", dom).group(0)
    assert 'data-status="ok"' in body, body
    assert 'data-drawn="6,6"' in body, body  # every frustum of both methods drawn
    assert 'data-t="1.000"' in body
    shots = {}
    for tv in ("0", "1"):
        shot = tmp_path / f"t{tv}.png"
        _chromium(["--window-size=1000,700", f"--screenshot={shot}"], tmp_path / f"ud{tv}s",
                  url + f"#t={tv}")
        shots[tv] = _canvas_pixels(shot)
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
    dom = _chromium(["--dump-dom"], tmp_path / "ud2", page2.resolve().as_uri())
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
