"""CO3D-like camera paths: a hand-held orbit around the object (world +Y up).

The camera circles the object's centre (a full or partial turn, direction random), its elevation
above the ground varies smoothly inside a range (default 5..45 degrees), its distance varies slowly,
and it has small roll, look-at jitter and per-frame shake. The focal length is fixed within a
sequence and drawn per sequence. Output is a :class:`Cameras` batch (OpenCV ``cam_from_world``).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from quacamfm.geometry.cameras import Cameras

__all__ = ["look_at", "orbit_cameras", "smooth_signal"]


def look_at(eye: np.ndarray, target: np.ndarray, roll: np.ndarray | float = 0.0) -> np.ndarray:
    """OpenCV ``R_cam_from_world`` ``(N, 3, 3)`` for cameras at ``eye (N, 3)`` looking at
    ``target (N, 3)`` with world +Y up (image rows go down the world Y axis), then rolled by
    ``roll (N,)`` radians about the optical axis."""
    eye, target = np.atleast_2d(eye), np.atleast_2d(target)
    fwd = target - eye
    fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
    up = np.array([0.0, 1.0, 0.0])
    right = np.cross(fwd, up)
    nr = np.linalg.norm(right, axis=-1, keepdims=True)
    if (nr < 1e-8).any():
        raise ValueError("look_at: the viewing direction is parallel to the world up axis (+Y)")
    right /= nr
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd], axis=-2)  # rows: camera axes in world coordinates
    roll = np.broadcast_to(np.asarray(roll, dtype=np.float64), (R.shape[0],))
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.zeros_like(R)
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    return Rz @ R


def smooth_signal(rng: np.random.Generator, s: np.ndarray, amp: float, n_waves: int = 2
                  ) -> np.ndarray:
    """A smooth random signal over ``s in [0, 1]`` with amplitude about ``amp``."""
    out = np.zeros_like(s)
    for _ in range(n_waves):
        f = rng.uniform(0.3, 1.5)
        out += np.sin(2 * math.pi * f * s + rng.uniform(0, 2 * math.pi))
    return amp * out / n_waves


def orbit_cameras(
    center: np.ndarray,
    radius_obj: float,
    n_frames: int,
    image_hw: tuple[int, int],
    rng: np.random.Generator,
    *,
    focal_ndc_range: tuple[float, float] = (1.5, 2.6),
    fill_range: tuple[float, float] = (0.75, 1.05),
    elevation_deg_range: tuple[float, float] = (5.0, 45.0),
    sweep_turns_range: tuple[float, float] = (0.7, 1.0),
    jitter_scale: float = 1.0,
) -> tuple[Cameras, dict]:
    """Draw one orbit.

    Args:
        center: ``(3,)`` object centre (world); the look-at target jitters around it.
        radius_obj: object radius; with the focal length and ``fill`` it sets the distance.
        n_frames: number of frames ``N``.
        image_hw: ``(H, W)``.
        rng: the sequence's generator.
        focal_ndc_range: isotropic NDC focal (shorter image side spans [-1, 1]).
        fill_range: projected object radius in NDC units at the nominal distance.
        elevation_deg_range: camera elevation bounds above the ground plane's horizon.
        sweep_turns_range: fraction of a full turn covered by the orbit.
        jitter_scale: multiplies roll, look-at jitter and shake (hand-held quality).

    Returns:
        ``(cameras (N,), info)``; ``info`` holds the drawn scalars (focal_ndc, sweep_turns, ...).
    """
    if n_frames < 1:
        raise ValueError(f"n_frames={n_frames} must be >= 1")
    H, W = image_hw
    s = np.arange(n_frames) / max(n_frames, 1)
    f_ndc = rng.uniform(*focal_ndc_range)
    fill = rng.uniform(*fill_range)
    dist0 = f_ndc * radius_obj / fill
    turns = rng.uniform(*sweep_turns_range)
    direction = rng.choice([-1.0, 1.0])
    a0 = rng.uniform(0, 2 * math.pi)
    warp = s + 0.02 * np.sin(2 * math.pi * s + rng.uniform(0, 2 * math.pi))
    az = a0 + direction * 2 * math.pi * turns * warp
    lo, hi = elevation_deg_range
    mid, half = rng.uniform(lo + 0.3 * (hi - lo), lo + 0.7 * (hi - lo)), 0.5 * (hi - lo)
    el = mid + smooth_signal(rng, s, rng.uniform(0.3, 0.8) * half)
    shake = math.radians(0.3) * jitter_scale
    az = az + rng.normal(0, shake, n_frames)
    el = np.radians(np.clip(el, lo, hi)) + rng.normal(0, shake, n_frames)
    el = np.clip(el, math.radians(lo), math.radians(hi))
    dist = dist0 * (1.0 + smooth_signal(rng, s, rng.uniform(0.03, 0.1)))
    target = np.asarray(center, dtype=np.float64)[None] + np.stack(
        [smooth_signal(rng, s, 0.04 * radius_obj * jitter_scale) for _ in range(3)], axis=1
    )
    eye = target + dist[:, None] * np.stack(
        [np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)], axis=1
    )
    roll = smooth_signal(rng, s, math.radians(2.5) * jitter_scale) + rng.normal(0, shake, n_frames)
    R = look_at(eye, target, roll)
    t = -np.einsum("nij,nj->ni", R, eye)
    smin = min(H, W) / 2.0
    focal_px = np.full((n_frames, 2), f_ndc * smin)
    principal_px = np.tile([W / 2.0, H / 2.0], (n_frames, 1))
    hw = np.tile([float(H), float(W)], (n_frames, 1))
    cams = Cameras(
        torch.from_numpy(R),
        torch.from_numpy(t),
        torch.from_numpy(focal_px),
        torch.from_numpy(principal_px),
        torch.from_numpy(hw),
    )
    info = {"focal_ndc": float(f_ndc), "fill": float(fill), "sweep_turns": float(turns),
            "distance": float(dist0)}
    return cams, info
