"""A tiny ray-cast scene with known cameras for the matching and SfM tests.

A textured cube on a textured ground plane (multi-scale value noise, seeded), seen by cameras
on an arc looking at the cube. World +Z is up; cameras are OpenCV ``cam_from_world``. Pixel
``(row, col)`` samples the ray through ``(col + 0.5, row + 0.5)`` (the project's convention).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from quacamfm.io import NamedCameras, write_cameras
from quacamfm.io.named import cameras_from_arrays


def _noise_texture(rng: np.random.Generator, size: int = 512) -> np.ndarray:
    tex = np.zeros((size, size))
    for cells, amp in ((8, 1.0), (16, 0.7), (32, 0.5), (64, 0.4), (128, 0.35), (256, 0.3)):
        grid = rng.random((cells + 1, cells + 1))
        x = np.linspace(0, cells, size, endpoint=False)
        i = x.astype(int)
        f = x - i
        g = grid[i][:, i] * np.outer(1 - f, 1 - f) + grid[i + 1][:, i] * np.outer(f, 1 - f)
        g += grid[i][:, i + 1] * np.outer(1 - f, f) + grid[i + 1][:, i + 1] * np.outer(f, f)
        tex += amp * g
    tex -= tex.min()
    return tex / tex.max()


def _sample(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    s = tex.shape[0]
    x = np.clip(u, 0.0, 1.0) * (s - 1)
    y = np.clip(v, 0.0, 1.0) * (s - 1)
    i, j = np.minimum(y.astype(int), s - 2), np.minimum(x.astype(int), s - 2)
    fy, fx = y - i, x - j
    return (tex[i, j] * (1 - fy) * (1 - fx) + tex[i + 1, j] * fy * (1 - fx)
            + tex[i, j + 1] * (1 - fy) * fx + tex[i + 1, j + 1] * fy * fx)


def look_at(centre: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)
            ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ``(R_cam_from_world, t_cam_from_world)`` of a camera at ``centre`` looking at
    ``target`` (+Y of the image pointing down, i.e. away from ``up``)."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


def arc_cameras(n: int, span_deg: float = 40.0, radius: float = 4.0, height: float = 2.0,
                seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` cameras on an arc around the cube: ``R (n, 3, 3)``, ``t (n, 3)``."""
    rng = np.random.default_rng(seed)
    az = np.radians(np.linspace(-span_deg / 2, span_deg / 2, n))
    Rs, ts = [], []
    for a in az:
        c = np.array([radius * np.cos(a), radius * np.sin(a), height + 0.2 * rng.standard_normal()])
        R, t = look_at(c, np.array([0.0, 0.0, 0.4]) + 0.1 * rng.standard_normal(3))
        Rs.append(R)
        ts.append(t)
    return np.stack(Rs), np.stack(ts)


class Scene:
    """``Scene(seed).render(R, t, f, hw)`` -> ``(image (H, W, 3) uint8, depth (H, W))``."""

    def __init__(self, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.ground = _noise_texture(rng)
        self.faces = [_noise_texture(rng) for _ in range(6)]

    def render(self, R: np.ndarray, t: np.ndarray, f: float, hw: tuple[int, int]
               ) -> tuple[np.ndarray, np.ndarray]:
        h, w = hw
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        d_cam = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], -1)
        d = d_cam @ R  # world directions (R^T d_cam)
        o = -R.T @ t
        depth = np.full((h, w), np.inf)
        val = np.zeros((h, w))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -o[2] / d[..., 2]  # ground z = 0
        hit = (s > 0) & np.isfinite(s)
        p = o + s[..., None] * d
        hit &= (np.abs(p[..., 0]) < 4.0) & (np.abs(p[..., 1]) < 4.0)  # a finite 8 x 8 ground
        val[hit] = _sample(self.ground, (p[hit, 0] + 4.0) / 8.0, (p[hit, 1] + 4.0) / 8.0)
        depth[hit] = s[hit]
        lo, hi = np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0])  # the cube
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tn = np.nanmax(np.minimum(t1, t2), -1)
        tf = np.nanmin(np.maximum(t1, t2), -1)
        cube = (tn < tf) & (tn > 0) & (tn < depth)
        p = o + tn[..., None] * d
        axis = np.argmax(np.stack([np.isclose(p[..., k], lo[k]) | np.isclose(p[..., k], hi[k])
                                   for k in range(3)], -1), -1)
        for k in range(3):
            for side, bound in ((0, lo[k]), (1, hi[k])):
                m = cube & (axis == k) & np.isclose(p[..., k], bound)
                a, b = [x for x in range(3) if x != k]
                val[m] = _sample(self.faces[2 * k + side], p[m, a] - lo[a], p[m, b] - lo[b])
        depth[cube] = tn[cube]
        shade = 0.25 + 0.75 * val
        img = np.clip(np.stack([shade, shade * 0.9 + 0.05, shade * 0.8 + 0.1], -1), 0, 1)
        return (img * 255 + 0.5).astype(np.uint8), depth  # z-depth (d_cam has z = 1)


def render_views(n: int = 5, hw: tuple[int, int] = (240, 320), f: float = 300.0,
                 span_deg: float = 40.0, seed: int = 0):
    """``(images list of (H, W, 3) uint8, depths, R (n, 3, 3), t (n, 3), f)``."""
    R, t = arc_cameras(n, span_deg, seed=seed)
    scene = Scene(seed)
    out = [scene.render(R[k], t[k], f, hw) for k in range(n)]
    return [o[0] for o in out], [o[1] for o in out], R, t, f


def write_photo_folder(folder, images, R, t, f: float, hw: tuple[int, int]) -> list[str]:
    """Write rendered ``images`` as ``folder/images/view<k>.png`` with their true pinhole cameras
    (focal ``f``, principal point at the image centre) in ``folder/transforms.json``; returns
    the image names."""
    folder = Path(folder)
    (folder / "images").mkdir(parents=True)
    names = [f"view{k}.png" for k in range(len(images))]
    for name, im in zip(names, images, strict=True):
        Image.fromarray(im).save(folder / "images" / name)
    n = len(names)
    cams = cameras_from_arrays(R, t, np.full((n, 2), f), np.tile([hw[1] / 2, hw[0] / 2], (n, 1)),
                               np.tile(hw, (n, 1)))
    write_cameras(folder / "transforms.json", NamedCameras(names, cams), fmt="transforms")
    return names
