"""One self-contained, offline HTML file showing predicted cameras and the flow that made them.

The page (``static/viewer.html`` + ``viewer.css`` + ``viewer.js``, all inlined, no network) draws
on a ``<canvas>`` with its own small perspective projection: each camera is a frustum (lines)
with its photo texture-mapped on the image plane (two affine triangles), its colour matching
the border of its photo in the thumbnail strip; ground truth, when known, is drawn dashed after a
similarity alignment to the prediction; mouse drag orbits, the wheel zooms; a time slider and a
play button animate the recorded flow from t = 0 to t = 1. When several methods are given
(e.g. QuacamFM, QuacamFM-lerp, diffusion), each gets its own view side by side (small
multiples) sharing the orbit and the time. With per-camera facts (``cameras_info``, see
:mod:`quacamfm.viz.camera_info`) a camera placed by the flow is drawn dotted with a hollow
marker at its centre, one registered by geometry solid with a filled marker; each camera's facts
are listed in the strip and in a tooltip when the pointer is over its frustum.

Poses are ``cam_from_world`` in OpenCV axes (+X right, +Y down, +Z forward), column vectors.
The page reads ``#t=0..1&yaw=&pitch=&zoom=&gt=0|1&photos=0|1&trail=0|1`` from the URL hash, and
reports ``<body data-status="ok">`` once drawn (``"error: ..."`` on any script error).
"""

from __future__ import annotations

import base64
import colorsys
import io
import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.geometry.alignment import umeyama
from quacamfm.geometry.cameras import camera_centres
from quacamfm.io.images import load_rgb
from quacamfm.utils import atomic_write_text

from .camera_info import GLOSSARY, camera_info_payload

__all__ = [
    "camera_colors",
    "thumbnail_data_uri",
    "align_to_prediction",
    "viewer_data",
    "render_viewer_html",
    "write_viewer",
]


def camera_colors(n: int) -> list[str]:
    """``n`` distinct ``"#rrggbb"`` colours (golden-ratio hues), shared by viewer and figures."""
    out = []
    for i in range(int(n)):
        h = (0.03 + i * 0.6180339887) % 1.0
        r, g, b = colorsys.hsv_to_rgb(h, 0.85, 0.85 if i % 2 == 0 else 0.7)
        out.append(f"#{int(r * 255):02x}{int(g * 255):02x}{int(b * 255):02x}")
    return out


def thumbnail_data_uri(image: Any, max_side: int = 96, quality: int = 80) -> str:
    """``data:image/jpeg;base64,...`` of ``image`` (PIL image, path, or ``(3, H, W)`` float
    tensor in [0, 1]) downscaled so its longer side is at most ``max_side``."""
    from PIL import Image

    if isinstance(image, (str, Path)):
        img, _ = load_rgb(image, max(int(max_side) * 4, 256))
    elif isinstance(image, torch.Tensor):
        arr = (image.detach().float().clamp(0, 1).permute(1, 2, 0).cpu().numpy() * 255 + 0.5)
        img = Image.fromarray(arr.astype(np.uint8))
    elif isinstance(image, Image.Image):
        img = image.convert("RGB")
    else:
        raise ValueError(f"thumbnail_data_uri: unsupported image type {type(image).__name__}")
    img = img.copy()
    img.thumbnail((int(max_side), int(max_side)), Image.Resampling.LANCZOS)
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=int(quality))
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _f64(x: Any) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x), dtype=torch.float64) if not isinstance(
        x, torch.Tensor) else x.detach().to("cpu", torch.float64)


def align_to_prediction(
    R_gt: Any, t_gt: Any, R_pred: Any, t_pred: Any
) -> tuple[torch.Tensor, torch.Tensor, float]:
    """Express ground-truth cameras in the prediction's world frame.

    A similarity ``x_pred = s Q x_gt + b`` is fitted from the true to the predicted camera
    centres (Umeyama with reflection guard, :func:`quacamfm.geometry.alignment.umeyama`); each
    true camera becomes ``R' = R_gt Q^T`` with centre ``s Q C_gt + b`` (``t' = -R' C'``).
    Inputs ``(N, 3, 3)``, ``(N, 3)``; returns ``(R' (N,3,3), t' (N,3), s)``, float64.
    """
    R_gt, t_gt, R_pred, t_pred = (_f64(v) for v in (R_gt, t_gt, R_pred, t_pred))
    c_gt, c_pred = camera_centres(R_gt, t_gt), camera_centres(R_pred, t_pred)
    s, Q, b = umeyama(c_gt, c_pred)
    if not float(s) > 0:  # degenerate (coincident true centres): rotate only, keep scale 1
        s = torch.tensor(1.0, dtype=torch.float64)
        b = c_pred.mean(0) - c_gt.mean(0)
    R_new = R_gt @ Q.T
    c_new = s * c_gt @ Q.T + b
    t_new = -(R_new @ c_new[..., None])[..., 0]
    return R_new, t_new, float(s)


def _r(x: torch.Tensor, digits: int = 5) -> Any:
    """Nested lists with ``digits`` significant digits (keeps the page small)."""
    def rnd(v):
        if isinstance(v, list):
            return [rnd(u) for u in v]
        return float(f"{v:.{digits}g}")

    return rnd(x.detach().to("cpu", torch.float64).tolist())


def viewer_data(
    names: list[str],
    methods: dict[str, dict[str, Any]],
    focal_px: Any,
    principal_px: Any,
    image_hw: Any,
    thumbnails: list[str | None] | None = None,
    gt: tuple[Any, Any] | None = None,
    uncertainty_deg: Any | None = None,
    title: str = "QuacamFM cameras",
    notes: list[str] | None = None,
    cameras_info: list[dict] | None = None,
) -> dict[str, Any]:
    """The JSON payload of the page.

    Args:
        names: N image names.
        methods: label -> ``{"R": (T, N, 3, 3) R_cam_from_world, "t": (T, N, 3)
            t_cam_from_world, "times": (T,) optional}``: the recorded flow, step 0 = prior
            (t = 0), last step = the prediction (t = 1). ``T = 1`` (no trajectory) is allowed.
            All methods must be in the same world frame for the shared view (the canonical
            frame: camera 0 = identity).
        focal_px, principal_px, image_hw: ``(N, 2)`` intrinsics (pixels) and (H, W) of the photos
            the thumbnails show (their aspect ratio shapes the frustums).
        thumbnails: N data URIs (see :func:`thumbnail_data_uri`) or None.
        gt: optional ``(R (N,3,3), t (N,3))`` true cameras in any frame; aligned to each
            method's prediction by :func:`align_to_prediction` (``methods[k]["gt"]``; the
            top-level ``"gt"`` is the first method's).
        uncertainty_deg: optional ``(N,)`` per-camera uncertainty shown in the strip.
        cameras_info: optional N dicts of per-camera provenance and confidence facts (keys of
            :mod:`quacamfm.viz.camera_info`: ``provenance`` ``"geometry"`` | ``"flow"``,
            ``inliers``, ``matches``, ``reproj_px``, ``spread_deg``, others shown as they are);
            each camera of the payload then has ``"info": {"prov", "facts"}`` and the payload
            a ``"glossary"`` of the words used.
    """
    n = len(names)
    if n < 1:
        raise ValueError("viewer_data needs at least one camera")
    if not methods:
        raise ValueError("viewer_data needs at least one method trajectory")
    focal, principal, hw = _f64(focal_px), _f64(principal_px), _f64(image_hw)
    for label, v in (("focal_px", focal), ("principal_px", principal), ("image_hw", hw)):
        if tuple(v.shape) != (n, 2):
            raise ValueError(f"viewer_data: {label} must have shape ({n}, 2), got "
                             f"{tuple(v.shape)}")
    if thumbnails is not None and len(thumbnails) != n:
        raise ValueError(f"viewer_data: {len(thumbnails)} thumbnails for {n} cameras")
    out_methods = []
    finals = []
    for label, m in methods.items():
        R, t = _f64(m["R"]), _f64(m["t"])
        if R.ndim == 3:
            R, t = R[None], t[None]
        if R.shape[1:] != (n, 3, 3) or t.shape[1:] != (n, 3) or R.shape[0] != t.shape[0]:
            raise ValueError(f"viewer_data: method {label!r}: R must be (T, {n}, 3, 3) and t "
                             f"(T, {n}, 3), got {tuple(R.shape)} and {tuple(t.shape)}")
        if not (torch.isfinite(R).all() and torch.isfinite(t).all()):
            raise ValueError(f"viewer_data: method {label!r} has NaN or infinite poses")
        T = R.shape[0]
        times = m.get("times")
        times = (torch.linspace(0.0, 1.0, T, dtype=torch.float64) if T > 1 else
                 torch.ones(1, dtype=torch.float64)) if times is None else _f64(times)
        if tuple(times.shape) != (T,):
            raise ValueError(f"viewer_data: method {label!r}: times must have shape ({T},)")
        C = camera_centres(R, t)
        finals.append((R[-1], t[-1], C[-1]))
        out_methods.append({"name": str(label), "times": _r(times, 6),
                            "R": _r(R.flatten(-2)), "C": _r(C)})
    R_f, t_f, C_f = finals[0]
    target = C_f.mean(0)
    pts = [c for _, _, c in finals]
    gt_out = None
    if gt is not None:  # aligned to each method's own prediction (shown in its view)
        for m, (R_m, t_m, _) in zip(out_methods, finals):
            R_g, t_g, _ = align_to_prediction(gt[0], gt[1], R_m, t_m)
            C_g = camera_centres(R_g, t_g)
            pts.append(C_g)
            m["gt"] = {"R": _r(R_g.flatten(-2)), "C": _r(C_g)}
        gt_out = out_methods[0]["gt"]
    radius = max(float((p - target).norm(dim=-1).max()) for p in pts)
    if not math.isfinite(radius) or radius <= 1e-9:
        radius = 1.0
    # world "up": mean of the cameras' up (-Y) directions, else camera 0's
    ups = (R_f.transpose(-1, -2) @ torch.tensor([0.0, -1.0, 0.0], dtype=torch.float64))
    up = ups.mean(0)
    if float(up.norm()) < 0.3:
        up = ups[0]
    view_from = C_f[0] if n == 1 or float((C_f[0] - target).norm()) > 1e-6 * radius else (
        target + torch.tensor([0.0, 0.0, -radius], dtype=torch.float64))
    unc = None if uncertainty_deg is None else _f64(uncertainty_deg)
    info = camera_info_payload(cameras_info, [str(nm) for nm in names])
    cams = []
    colors = camera_colors(n)
    for i, name in enumerate(names):
        u = None if unc is None or not math.isfinite(float(unc[i])) else round(float(unc[i]), 3)
        cams.append({"name": str(name), "color": colors[i],
                     "thumb": thumbnails[i] if thumbnails is not None else None,
                     "hw": _r(hw[i]), "focal": _r(focal[i]), "principal": _r(principal[i]),
                     "unc": u})
        if info is not None:
            cams[-1]["info"] = info[i]
    return {
        "title": str(title),
        "notes": list(notes or []),
        "cameras": cams,
        "methods": out_methods,
        "gt": gt_out,
        "up": _r(up / up.norm()),
        "target": _r(target),
        "view_from": _r(view_from),
        "radius": radius,
        "frustum_depth": 0.3 * radius / max(1.0, math.sqrt(n) / 2.0),
        **({"glossary": GLOSSARY} if info is not None else {}),
    }


def _static(name: str) -> str:
    return resources.files("quacamfm.viz").joinpath("static", name).read_text(encoding="utf-8")


def _put(template: str, key: str, value: str) -> str:
    marker = f"/*__{key}__*/"
    if template.count(marker) != 1:
        raise RuntimeError(f"viewer template: placeholder {marker} must appear exactly once")
    head, tail = template.split(marker)
    return head + value + tail


def render_viewer_html(data: dict[str, Any]) -> str:
    """The complete page for a :func:`viewer_data` payload (CSS, JS and data inlined)."""
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    payload = payload.replace("</", "<\\/").replace("<!--", "<\\!--")
    html = _static("viewer.html")
    html = _put(html, "CSS", _static("viewer.css"))
    html = _put(html, "JS", _static("viewer.js"))
    return _put(html, "DATA", payload)


def write_viewer(path: str | Path, *args: Any, **kwargs: Any) -> Path:
    """:func:`viewer_data` (same arguments) rendered and written to ``path`` atomically."""
    path = Path(path)
    atomic_write_text(path, render_viewer_html(viewer_data(*args, **kwargs)))
    return path
