"""Procedural scenes and captures of the ``proc`` preset (synthetic version 2.0).

Every sequence draws a **new object or scene** from its own generator (nothing is shared between
sequences except the families below), so the data cannot be memorised by category:

Training styles (the preset's *seen* "categories" are capture types):

* ``proc_object`` -- a CO3D-like hand-held orbit around one random object: a random composition
  of 2..7 primitives (boxes, ellipsoids, cone frustums) attached to each other at random
  positions, sizes and tilts, or (15%) a rotationally symmetric stack of solids of revolution
  with banded textures; on a textured ground plane in front of a backdrop.
* ``proc_room`` -- the camera inside a textured room circles a cluster of objects.
* ``proc_forward`` -- an LLFF-like forward-facing capture: camera centres on a small vertical
  patch facing into a room, looking ahead with small orientation jitter.
* ``proc_walk`` -- a RealEstate10K-like walk-through: the camera walks forward along a room at
  eye height, turning slowly; written in the RealEstate10K format as well (test split).

Materials of the training styles: plain colours, stripes, checkers, noise blobs, procedural
image textures (value noise, stripes, checkers, dots) and natural-image textures of the
``train`` family (:mod:`.textures`); near-white light from 25..80 degrees of elevation with an
ambient term of 0.2..0.5; random focal lengths (per sequence) and image aspect ratios.

Held-out renderer style (the *unseen* category ``heldout_object``, test split only, never in
training): its own shape family (tubes: chains of 7..12 cone-frustum segments with ball joints
along an arch, a helix or a random smooth walk), its own texture family (the ``heldout``
natural images and concentric rings, a pattern no training style uses; value noise in random
colours is the one pattern both families share) and its own lighting
(strongly coloured, low light from 8..25 degrees of elevation, dim coloured ambient).

Version 2.1 adds random affine deformations of the training styles' objects; version 2.2 widens
the ``proc_object`` orbits' focal and arc ranges (:func:`procedural_sequence`).

World +Y is up, the floor is ``y = 0``, cameras are OpenCV ``cam_from_world``.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, replace

import numpy as np
import torch

from quacamfm.geometry.cameras import Cameras

from .render import (
    BOX,
    ELLIPSOID,
    FRUSTUM,
    TEX_BLOBS,
    TEX_CHECKER,
    TEX_PLAIN,
    TEX_RINGS,
    TEX_STRIPES,
    Environment,
    Primitive,
    Scene,
)
from .shapes import random_color, random_unit, rot_y
from .textures import random_texture
from .trajectory import look_at, orbit_cameras, smooth_signal

__all__ = [
    "TRAIN_CAPTURES",
    "HELDOUT_CAPTURES",
    "PROCEDURAL_CATEGORIES",
    "WALK_CATEGORIES",
    "OBJECT_FOCAL_NDC_RANGE",
    "OBJECT_SWEEP_TURNS_RANGE",
    "procedural_sequence",
]

TRAIN_CAPTURES: tuple[str, ...] = ("proc_object", "proc_room", "proc_forward", "proc_walk")
HELDOUT_CAPTURES: tuple[str, ...] = ("heldout_object",)
PROCEDURAL_CATEGORIES: tuple[str, ...] = TRAIN_CAPTURES + HELDOUT_CAPTURES
#: captures also written in the RealEstate10K format
WALK_CATEGORIES: tuple[str, ...] = ("proc_walk",)


class _Pool:
    """The image textures of one scene (indices into ``Scene.textures``)."""

    def __init__(self, rng: np.random.Generator, family: str) -> None:
        self.rng, self.family, self.images, self.sources = rng, family, [], []

    def add(self, p_image: float = 0.6) -> int:
        self.images.append(random_texture(self.rng, self.family, p_image, self.sources))
        return len(self.images) - 1


def _hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    return tuple(float(x) for x in colorsys.hsv_to_rgb(h % 1.0, s, v))


def _color(rng: np.random.Generator, sat=(0.2, 0.9), val=(0.35, 0.95)):
    return random_color(rng, sat, val)


def _frame_from_y(v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A rotation (columns = local axes in world) whose local +Y is the unit vector ``v``, with
    a random twist about it."""
    y = v / np.linalg.norm(v)
    a = random_unit(rng)
    if abs(float(a @ y)) > 0.9:
        a = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(a, y)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)


def _material(rng: np.random.Generator, pool: _Pool, heldout: bool, banded: bool = False
              ) -> dict:
    c1, c2 = _color(rng), _color(rng)
    waves = tuple((*(float(x) for x in random_unit(rng)), float(rng.uniform(0, 2 * math.pi)))
                  for _ in range(3))
    mat = {"color1": c1, "color2": c2, "tex_freq": float(rng.uniform(2.0, 8.0)),
           "tex_axis": tuple(float(x) for x in random_unit(rng)), "tex_waves": waves}
    if banded:
        mat.update(texture=int(rng.choice([TEX_PLAIN, TEX_STRIPES, TEX_STRIPES])),
                   tex_axis=(0.0, 1.0, 0.0))
        return mat
    u = rng.uniform()
    if heldout:
        if u < 0.4:
            mat["texture"] = TEX_RINGS
        elif u < 0.9:
            mat.update(texture=TEX_PLAIN, image_tex=pool.add(0.6),
                       image_scale=float(rng.uniform(0.7, 3.0)))
        else:
            mat["texture"] = TEX_PLAIN
        return mat
    if u < 0.15:
        mat["texture"] = TEX_PLAIN
    elif u < 0.5:
        mat["texture"] = int(rng.choice([TEX_STRIPES, TEX_CHECKER, TEX_BLOBS]))
    else:
        mat.update(texture=TEX_PLAIN, image_tex=pool.add(0.6),
                   image_scale=float(rng.uniform(0.5, 3.0)))
    return mat


def _mat(M: np.ndarray) -> tuple:
    """A ``(3, 3)`` array as the nested float tuple that :class:`Primitive` stores."""
    return tuple(tuple(float(x) for x in row) for row in M)


def _prim(kind: str, center, size, R=None, **mat) -> Primitive:
    R = np.eye(3) if R is None else np.asarray(R)
    return Primitive(kind=kind, center=tuple(float(x) for x in center),
                     size=tuple(float(x) for x in size),
                     R_world_from_local=_mat(R), **mat)


def _transformed(prims: list[Primitive], R: np.ndarray, shift: np.ndarray, scale: float
                 ) -> list[Primitive]:
    """``x -> scale R x + shift`` applied to every primitive."""
    out = []
    for p in prims:
        c = scale * (R @ np.asarray(p.center)) + shift
        Rp = R @ np.asarray(p.R_world_from_local)
        out.append(Primitive(
            kind=p.kind, center=tuple(float(x) for x in c),
            size=tuple(float(x) * scale for x in p.size),
            R_world_from_local=_mat(Rp),
            color1=p.color1, color2=p.color2, texture=p.texture,
            tex_freq=p.tex_freq / scale, tex_axis=p.tex_axis, tex_waves=p.tex_waves,
            image_tex=p.image_tex, image_scale=p.image_scale / scale, deform=p.deform,
        ))
    return out


def _random_linear(rng: np.random.Generator, strength: float, max_cond: float) -> np.ndarray:
    """A random ``(3, 3)`` shear-and-stretch ``I + s G`` (``G`` standard normal / sqrt(3),
    ``s ~ U(0, strength)``), halved until ``det > 0`` and the condition number is at most
    ``max_cond``."""
    s = rng.uniform(0.0, strength)
    G = rng.normal(size=(3, 3)) / math.sqrt(3.0)
    A = np.eye(3) + s * G
    while np.linalg.det(A) <= 0 or np.linalg.cond(A) > max_cond:
        s *= 0.5
        A = np.eye(3) + s * G
    return A


def _deformed(prims: list[Primitive], rng: np.random.Generator, strength: float
              ) -> list[Primitive]:
    """Random affine deformations of an object (version 2.1): each primitive sheared and
    stretched about its own centre with probability 1/2, then (with probability 0.7) the whole
    object by one more map ``x -> A x`` (attachments between primitives are kept)."""
    out = [replace(p, deform=_mat(_random_linear(rng, strength, 3.0)))
           if rng.uniform() < 0.5 else p for p in prims]
    if rng.uniform() < 0.7:
        A = _random_linear(rng, strength, 4.0)
        glob = []
        for p in out:
            R = np.asarray(p.R_world_from_local, dtype=np.float64)
            D = np.asarray(p.deform, dtype=np.float64) if p.deform else np.eye(3)
            glob.append(replace(p, center=tuple(float(x) for x in A @ np.asarray(p.center)),
                                deform=_mat(R.T @ A @ R @ D)))
        out = glob
    return out


def _bounds(prims: list[Primitive]) -> tuple[np.ndarray, np.ndarray]:
    boxes = [p.aabb() for p in prims]
    return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)


def _normalised(prims: list[Primitive], radius: float, yaw: float,
                at: tuple[float, float] = (0.0, 0.0)) -> list[Primitive]:
    """Scale the object to bounding radius ``radius``, turn it by ``yaw`` about +Y, and rest it
    on ``y = 0`` centred over ``at = (x, z)``."""
    lo, hi = _bounds(prims)
    r = 0.5 * float(np.linalg.norm(hi - lo))
    s = radius / max(r, 1e-6)
    R = rot_y(yaw)
    out = _transformed(prims, R, np.zeros(3), s)
    lo, hi = _bounds(out)
    c = 0.5 * (lo + hi)
    return _transformed(out, np.eye(3), np.array([at[0] - c[0], -lo[1], at[1] - c[2]]), 1.0)


def _size(rng: np.random.Generator, kind: str, scale: float) -> tuple[float, float, float]:
    if kind == FRUSTUM:
        r0 = scale * rng.uniform(0.3, 1.0)
        r1 = r0 * rng.uniform(0.1, 1.5)
        return (r0, r1, scale * rng.uniform(0.3, 1.2))
    return tuple(float(x) for x in scale * rng.uniform(0.25, 1.0, size=3))


def _composition(rng: np.random.Generator, pool: _Pool) -> list[Primitive]:
    """2..7 random primitives, each attached to a random earlier one (training family)."""
    kinds = (BOX, ELLIPSOID, FRUSTUM)
    base_scale = rng.uniform(0.25, 0.5)
    k0 = kinds[int(rng.integers(3))]
    prims = [_prim(k0, (0.0, 0.0, 0.0), _size(rng, k0, base_scale),
                   rot_y(rng.uniform(0, 2 * math.pi)), **_material(rng, pool, False))]
    for _ in range(int(rng.integers(1, 7))):
        parent = prims[int(rng.integers(len(prims)))]
        lo, hi = parent.aabb()
        c = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo)
        if rng.uniform() < 0.45:  # on top
            point = c + np.array([rng.uniform(-0.6, 0.6) * half[0], half[1],
                                  rng.uniform(-0.6, 0.6) * half[2]])
        else:  # on a side
            ang = rng.uniform(0, 2 * math.pi)
            point = c + np.array([math.cos(ang) * half[0], rng.uniform(-0.8, 0.8) * half[1],
                                  math.sin(ang) * half[2]])
        kind = kinds[int(rng.integers(3))]
        lean = rng.uniform(0, 1.2) * random_unit(rng)
        tilt = _frame_from_y(np.array([0.0, 1.0, 0.0]) + lean, rng)
        prims.append(_prim(kind, point, _size(rng, kind, base_scale * rng.uniform(0.25, 0.8)),
                           tilt, **_material(rng, pool, False)))
    return prims


def _lathe(rng: np.random.Generator, pool: _Pool) -> list[Primitive]:
    """A rotationally symmetric stack of 2..4 solids of revolution about +Y, banded."""
    prims, y = [], 0.0
    for _ in range(int(rng.integers(2, 5))):
        if rng.uniform() < 0.6:
            r0, r1, h = rng.uniform(0.1, 0.4), rng.uniform(0.05, 0.4), rng.uniform(0.08, 0.4)
            prims.append(_prim(FRUSTUM, (0, y + h, 0), (r0, r1, h),
                               **_material(rng, pool, False, banded=True)))
            y += 2 * h
        else:
            r, h = rng.uniform(0.1, 0.4), rng.uniform(0.08, 0.35)
            prims.append(_prim(ELLIPSOID, (0, y + h * 0.9, 0), (r, h, r),
                               **_material(rng, pool, False, banded=True)))
            y += 1.8 * h
    return prims


def _tube(rng: np.random.Generator, pool: _Pool) -> list[Primitive]:
    """Held-out shape family: a tube of 7..12 frustum segments with ball joints along an arch,
    a helix or a random smooth walk."""
    m = int(rng.integers(7, 13))
    s = np.linspace(0.0, 1.0, m + 1)
    kind = int(rng.integers(3))
    if kind == 0:  # arch in a vertical plane
        a = math.pi * s * rng.uniform(0.7, 1.0)
        pts = np.stack([np.cos(a), np.sin(a) * rng.uniform(0.6, 1.4), np.zeros_like(a)], 1)
    elif kind == 1:  # helix
        turns = rng.uniform(0.8, 2.0)
        a = 2 * math.pi * turns * s
        pts = np.stack([np.cos(a) * 0.5, s * rng.uniform(0.8, 1.6), np.sin(a) * 0.5], 1)
    else:  # smooth random walk
        steps = np.cumsum(rng.normal(size=(m + 1, 3)) * 0.3 + np.array([0.0, 0.15, 0.0]), 0)
        k = np.array([0.25, 0.5, 0.25])
        pts = np.stack([np.convolve(steps[:, j], k, mode="same") for j in range(3)], 1)
    r0 = rng.uniform(0.06, 0.14)
    taper = rng.uniform(0.4, 1.2)
    rad = r0 * (1 + (taper - 1) * s)
    mat_a, mat_b = _material(rng, pool, True), _material(rng, pool, True)
    prims = []
    for i in range(m):
        d = pts[i + 1] - pts[i]
        L = float(np.linalg.norm(d))
        if L < 1e-6:
            continue
        prims.append(_prim(FRUSTUM, 0.5 * (pts[i] + pts[i + 1]), (rad[i], rad[i + 1], 0.5 * L),
                           _frame_from_y(d, rng), **(mat_a if i % 2 == 0 else mat_b)))
        if i % 2 == 0:
            prims.append(_prim(ELLIPSOID, pts[i], (rad[i] * 1.3,) * 3, **mat_b))
    return prims


def _light(rng: np.random.Generator, heldout: bool, indoor: bool = False) -> dict:
    if heldout:
        el, sat = rng.uniform(8, 25), rng.uniform(0.45, 0.75)
        h = rng.uniform()
        return {"light_dir": _dir(math.radians(el), rng.uniform(0, 2 * math.pi)),
                "light_color": _hsv(h, sat, 1.0),
                "ambient": float(rng.uniform(0.08, 0.18)),
                "ambient_color": _hsv(h + 0.5, 0.3, 1.0)}
    el = rng.uniform(50, 85) if indoor else rng.uniform(25, 80)
    return {"light_dir": _dir(math.radians(el), rng.uniform(0, 2 * math.pi)),
            "light_color": _hsv(rng.uniform(), rng.uniform(0.0, 0.15), 1.0),
            "ambient": float(rng.uniform(0.35, 0.6) if indoor else rng.uniform(0.2, 0.5)),
            "ambient_color": _hsv(rng.uniform(), rng.uniform(0.0, 0.1), 1.0)}


def _dir(el: float, az: float) -> tuple[float, float, float]:
    return (math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az))


def _outdoor_env(rng: np.random.Generator, pool: _Pool, heldout: bool) -> Environment:
    n_panels = int(rng.integers(4, 10))
    waves = tuple((float(math.cos(a)), 0.0, float(math.sin(a)), float(rng.uniform(0, 2 * math.pi)))
                  for a in rng.uniform(0, 2 * math.pi, size=3))
    return Environment(
        ground1=_color(rng, sat=(0.0, 0.5), val=(0.35, 0.85)),
        ground2=_color(rng, sat=(0.0, 0.5), val=(0.15, 0.55)),
        ground_tile=float(rng.uniform(0.2, 0.8)),
        ground_tint=_color(rng),
        ground_waves=waves,
        ground_blob_freq=float(rng.uniform(0.3, 0.9)),
        fog_dist=float(rng.uniform(6.0, 14.0)),
        horizon=_color(rng, sat=(0.0, 0.3), val=(0.6, 0.95)),
        zenith=_color(rng, sat=(0.1, 0.6), val=(0.4, 0.9)),
        backdrop_palette=tuple(_color(rng) for _ in range(n_panels)),
        backdrop_offset=float(rng.uniform(0, 2 * math.pi)),
        ground_tex=pool.add(0.6) if rng.uniform() < 0.7 else -1,
        ground_tex_scale=float(rng.uniform(0.3, 1.5)),
        backdrop_tex=pool.add(0.7) if rng.uniform() < 0.7 else -1,
        backdrop_tex_repeats=float(rng.integers(1, 5)),
        **_light(rng, heldout),
    )


@dataclass
class _Room:
    hx: float
    hz: float
    height: float


def _room_env(rng: np.random.Generator, pool: _Pool, room: _Room) -> Environment:
    shared = pool.add(0.6) if rng.uniform() < 0.5 else None
    walls = [shared if shared is not None else (pool.add(0.6) if rng.uniform() < 0.8 else -1)
             for _ in range(4)]
    tex = (pool.add(0.7), pool.add(0.4) if rng.uniform() < 0.4 else -1, *walls)
    return Environment(
        room=(room.hx, room.hz, room.height), room_tex=tex,
        room_colors=tuple(_color(rng, sat=(0.0, 0.5), val=(0.4, 0.95)) for _ in range(6)),
        room_tex_scale=float(rng.uniform(0.3, 1.2)),
        **_light(rng, False, indoor=True),
    )


def _object(rng: np.random.Generator, pool: _Pool, radius: float, at=(0.0, 0.0),
            deform: float = 0.0) -> list[Primitive]:
    """A random object: a banded lathe (15%) or a composition; with ``deform > 0`` a
    composition is deformed (:func:`_deformed`; lathes stay rotationally symmetric)."""
    if rng.uniform() < 0.15:
        prims = _lathe(rng, pool)
    else:
        prims = _composition(rng, pool)
        if deform > 0:
            prims = _deformed(prims, rng, deform)
    return _normalised(prims, radius, rng.uniform(0, 2 * math.pi), at)


def _cameras(R: np.ndarray, eye: np.ndarray, f_ndc: float, image_hw: tuple[int, int]) -> Cameras:
    n = R.shape[0]
    H, W = image_hw
    t = -np.einsum("nij,nj->ni", R, eye)
    f = f_ndc * min(H, W) / 2.0
    return Cameras(torch.from_numpy(R), torch.from_numpy(t),
                   torch.from_numpy(np.full((n, 2), f)),
                   torch.from_numpy(np.tile([W / 2.0, H / 2.0], (n, 1))),
                   torch.from_numpy(np.tile([float(H), float(W)], (n, 1))))


def _grouped(objects: list[list[Primitive]]) -> tuple[tuple[Primitive, ...], tuple]:
    """Primitives of several objects and their index groups (:attr:`Scene.groups`)."""
    prims, groups = [], []
    for obj in objects:
        groups.append(tuple(range(len(prims), len(prims) + len(obj))))
        prims += obj
    return tuple(prims), tuple(groups)


def _wall_objects(rng: np.random.Generator, pool: _Pool, room: _Room, keep_out: float,
                  count: int, deform: float = 0.0) -> list[list[Primitive]]:
    """``count`` objects standing near the walls, outside the central ``keep_out`` box."""
    objs = []
    for _ in range(count):
        r = rng.uniform(0.25, 0.7)
        side = int(rng.integers(4))

        def band(h: float, r: float = r) -> float:  # between the keep-out box and the wall
            lo = max(keep_out, h - 1.0)
            return rng.uniform(lo, max(lo, h - r))

        if side < 2:
            x = (1 if side else -1) * band(room.hx)
            z = rng.uniform(-room.hz + r, room.hz - r)
        else:
            z = (1 if side == 3 else -1) * band(room.hz)
            x = rng.uniform(-room.hx + r, room.hx - r)
        objs.append(_object(rng, pool, r, (x, z), deform))
    return objs


#: the object orbits' focal range (NDC, shorter image side) and fraction of a turn, versions 2.0
#: and 2.1 (version 2.2 widens both for the training style; the held-out style keeps these)
OBJECT_FOCAL_NDC_RANGE: tuple[float, float] = (1.1, 3.2)
OBJECT_SWEEP_TURNS_RANGE: tuple[float, float] = (0.25, 1.0)


def _scene_object(rng, pool, image_hw, n, heldout, deform=0.0,
                  focal_ndc_range=OBJECT_FOCAL_NDC_RANGE,
                  sweep_turns_range=OBJECT_SWEEP_TURNS_RANGE):
    prims = (_normalised(_tube(rng, pool), rng.uniform(0.5, 0.9), rng.uniform(0, 2 * math.pi))
             if heldout else _object(rng, pool, rng.uniform(0.5, 0.9), deform=deform))
    env = _outdoor_env(rng, pool, heldout)
    scene = Scene("heldout_object" if heldout else "proc_object", tuple(prims), env,
                  tuple(pool.images))
    cams, info = orbit_cameras(scene.center, scene.radius, n, image_hw, rng,
                               focal_ndc_range=focal_ndc_range, fill_range=(0.6, 1.1),
                               elevation_deg_range=(0.0, 60.0),
                               sweep_turns_range=sweep_turns_range)
    return scene, cams, info


def _scene_room(rng, pool, image_hw, n, deform=0.0):
    room = _Room(rng.uniform(2.5, 4.5), rng.uniform(2.5, 4.5), rng.uniform(2.4, 3.4))
    objs = []
    for _ in range(int(rng.integers(1, 4))):
        ang, rr = rng.uniform(0, 2 * math.pi), rng.uniform(0.0, 0.5)
        objs.append(_object(rng, pool, rng.uniform(0.3, 0.6),
                            (rr * math.cos(ang), rr * math.sin(ang)), deform))
    lo, hi = _bounds([p for o in objs for p in o])
    center = 0.5 * (lo + hi)
    r_obj = 0.5 * float(np.linalg.norm(hi - lo))
    limit = min(room.hx, room.hz) - 1.0
    objs += _wall_objects(rng, pool, room, limit + 0.5, int(rng.integers(0, 5)), deform)
    prims, groups = _grouped(objs)
    scene = Scene("proc_room", prims, _room_env(rng, pool, room), tuple(pool.images), groups)
    f = rng.uniform(0.9, 1.8)
    dist = rng.uniform(min(r_obj + 0.8, limit - 0.1), limit)
    el_max = math.degrees(math.asin(min(0.95, (room.height - 0.3 - center[1]) / dist)))
    cams, info = orbit_cameras(center, r_obj, n, image_hw, rng, focal_ndc_range=(f, f),
                               fill_range=(f * r_obj / dist,) * 2,
                               elevation_deg_range=(0.0, max(5.0, min(40.0, el_max))),
                               sweep_turns_range=(0.25, 0.8))
    info["room"] = [room.hx, room.hz, room.height]
    return scene, cams, info


def _scene_forward(rng, pool, image_hw, n, deform=0.0):
    room = _Room(rng.uniform(2.0, 4.0), rng.uniform(2.5, 4.5), rng.uniform(2.4, 3.4))
    objs = []
    for _ in range(int(rng.integers(2, 7))):
        r = rng.uniform(0.2, 0.6)
        objs.append(_object(rng, pool, r, (rng.uniform(-room.hx + r, room.hx - r),
                                           rng.uniform(-room.hz + 1.8, room.hz - r)), deform))
    prims, groups = _grouped(objs)
    scene = Scene("proc_forward", prims, _room_env(rng, pool, room), tuple(pool.images), groups)
    base = np.array([rng.uniform(-0.5, 0.5) * room.hx, rng.uniform(1.0, 1.7), -room.hz + 0.6])
    target = np.array([rng.uniform(-0.5, 0.5) * room.hx, rng.uniform(0.3, 1.2),
                       rng.uniform(0.0, room.hz * 0.8)])
    fwd = target - base
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    sx, sy = rng.uniform(0.15, 0.6), rng.uniform(0.05, 0.3)
    cols = int(math.ceil(math.sqrt(n * 1.5)))
    idx = np.arange(n)
    row, col = idx // cols, idx % cols
    col = np.where(row % 2 == 1, cols - 1 - col, col)  # serpentine order
    rows = max(int(row.max()) + 1, 1)
    a = (col / max(cols - 1, 1) - 0.5) * 2 * sx + rng.normal(0, 0.1 * sx, n)
    b = (row / max(rows - 1, 1) - 0.5) * 2 * sy + rng.normal(0, 0.1 * sy, n)
    eye = base[None] + a[:, None] * right[None] + b[:, None] * up[None]
    dist = float(np.linalg.norm(target - base))
    look = target[None] + rng.normal(0.0, dist * math.tan(math.radians(3.0)), (n, 3))
    R = look_at(eye, look, rng.normal(0, math.radians(1.5), n))
    f = rng.uniform(1.0, 2.2)
    return scene, _cameras(R, eye, f, image_hw), {"focal_ndc": float(f), "spread": [sx, sy]}


def _scene_walk(rng, pool, image_hw, n, deform=0.0):
    room = _Room(rng.uniform(1.8, 3.0), rng.uniform(3.5, 6.0), rng.uniform(2.4, 3.2))
    keep = room.hx - 1.0
    prims, groups = _grouped(_wall_objects(rng, pool, room, keep + 0.3, int(rng.integers(3, 8)),
                                           deform))
    scene = Scene("proc_walk", prims, _room_env(rng, pool, room), tuple(pool.images), groups)
    s = np.linspace(0.0, 1.0, n)
    length = rng.uniform(1.0, 2 * room.hz - 2.0)
    z0 = -room.hz + 0.8
    direction = 1.0
    if rng.uniform() < 0.5:  # walk the other way
        z0, direction = -z0, -1.0
    lat = np.clip(smooth_signal(rng, s, rng.uniform(0.1, 0.4)), -keep + 0.2, keep - 0.2)
    eye = np.stack([lat, rng.uniform(1.3, 1.7) + smooth_signal(rng, s, 0.03, 3),
                    z0 + direction * length * s], 1)
    yaw = smooth_signal(rng, s, math.radians(rng.uniform(5, 30)))
    yaw = yaw + (0.0 if direction > 0 else math.pi)
    pitch = smooth_signal(rng, s, math.radians(5)) - math.radians(rng.uniform(0, 10))
    fwd = np.stack([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)], 1)
    R = look_at(eye, eye + fwd, rng.normal(0, math.radians(1.0), n))
    f = rng.uniform(0.9, 1.6)
    return scene, _cameras(R, eye, f, image_hw), {"focal_ndc": float(f),
                                                  "walk_length": float(length)}


def procedural_sequence(category: str, rng: np.random.Generator, num_frames: int,
                        image_hw: tuple[int, int], deform: float = 0.0,
                        object_focal_ndc_range: tuple[float, float] = OBJECT_FOCAL_NDC_RANGE,
                        object_sweep_turns_range: tuple[float, float] = OBJECT_SWEEP_TURNS_RANGE,
                        ) -> tuple[Scene, Cameras, dict]:
    """Draw one procedural scene and its ``num_frames`` cameras (see the module docstring).

    ``deform`` (version 2.1; 0 = version 2.0, draw for draw): strength of the random affine
    deformations of the training styles' objects (:func:`_deformed`); the held-out style's
    tubes are never deformed.

    ``object_focal_ndc_range`` and ``object_sweep_turns_range`` (version 2.2): the ranges of the
    ``proc_object`` orbits' focal length (NDC, shorter image side) and fraction of a turn. Only
    the drawn values change with them (the same number of draws), so a sequence keeps its scene
    and everything else; the held-out style always uses the version 2.0 ranges.

    Returns ``(scene, cameras (N,), info)``; everything is a function of ``rng``'s state.
    ``info["texture_sources"]`` names the origin of every image texture of the scene (in the
    order of ``scene.textures``: ``"image:<bank file>"`` or ``"pattern:<kind>"``)."""
    builders = {
        "proc_object": lambda pool: _scene_object(rng, pool, image_hw, num_frames, False,
                                                  deform, object_focal_ndc_range,
                                                  object_sweep_turns_range),
        "heldout_object": lambda pool: _scene_object(rng, pool, image_hw, num_frames, True),
        "proc_room": lambda pool: _scene_room(rng, pool, image_hw, num_frames, deform),
        "proc_forward": lambda pool: _scene_forward(rng, pool, image_hw, num_frames, deform),
        "proc_walk": lambda pool: _scene_walk(rng, pool, image_hw, num_frames, deform),
    }
    if category not in builders:
        raise ValueError(f"unknown procedural category {category!r}; known: "
                         f"{list(PROCEDURAL_CATEGORIES)}")
    pool = _Pool(rng, "heldout" if category in HELDOUT_CAPTURES else "train")
    scene, cams, info = builders[category](pool)
    info["texture_sources"] = list(pool.sources)
    return scene, cams, info
