"""Shared by the viewer tests: a known camera orbit, a flow towards it, tiny thumbnails, and
a headless chromium runner (the tests that need it skip when chromium is absent)."""

from __future__ import annotations

import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import roma
import torch
from PIL import Image

from quacamfm.viz.viewer import thumbnail_data_uri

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


def chromium_run(args: list[str], tmp: Path, url: str, timeout: int = 60) -> str:
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", "--hide-scrollbars", f"--user-data-dir={tmp}",
           "--virtual-time-budget=4000", *args, url]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise AssertionError(f"chromium failed ({r.returncode}): {r.stderr[-2000:]}")
    return r.stdout


def canvas_pixels(png: Path) -> np.ndarray:
    img = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    return img[80:420, 10:490]  # inside the first view's canvas (window 1000 x 700)
