"""A small CPU ray caster for the synthetic CO3D-format dataset.

World frame: **+Y is up**, the ground is the plane ``y = 0`` and objects rest on it, roughly
centred on the Y axis. Cameras are :class:`quacamfm.geometry.cameras.Cameras` (OpenCV
``cam_from_world``, column vectors). Pixel ``(row i, col j)`` covers ``[j, j+1) x [i, i+1)`` in
continuous image coordinates, so its centre is ``(u, v) = (j + 0.5, i + 0.5)`` and the ray through
it is ``R^T ((u - cx) / fx, (v - cy) / fy, 1)``; this matches the PyTorch3D/CO3D isotropic NDC
convention, where the principal point ``(W/2, H/2)`` is the exact image centre.

Objects are unions of analytic primitives (box, ellipsoid, capped cone frustum / cylinder) in their
own local frames; intersections are solved in closed form and vectorised over pixels and
primitives. Shading: Lambert + ambient under one directional light, with cast shadows. Textures
(stripes, checker, sine-noise blobs) live in each primitive's local frame. The background is a
textured ground plane (checker + blobs, fogged with distance) and a backdrop whose colour depends
on the azimuth and elevation of the view ray, so the background also carries viewpoint cues.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import torch

from quacamfm.geometry.cameras import Cameras

__all__ = [
    "BOX",
    "ELLIPSOID",
    "FRUSTUM",
    "TEX_PLAIN",
    "TEX_STRIPES",
    "TEX_CHECKER",
    "TEX_BLOBS",
    "TEX_RINGS",
    "ROOM_SURFACES",
    "Primitive",
    "Environment",
    "Scene",
    "render_view",
]

BOX, ELLIPSOID, FRUSTUM = "box", "ellipsoid", "frustum"
TEX_PLAIN, TEX_STRIPES, TEX_CHECKER, TEX_BLOBS = 0, 1, 2, 3
#: concentric rings about the primitive's local origin (used only by the held-out style)
TEX_RINGS = 4
#: room surfaces, in the order of :attr:`Environment.room_tex`
ROOM_SURFACES = ("floor", "ceiling", "-x", "+x", "-z", "+z")
_KINDS = (BOX, ELLIPSOID, FRUSTUM)
_EPS = 1e-4
_INF = float("inf")


@dataclass(frozen=True)
class Primitive:
    """One solid primitive in its local frame.

    Attributes:
        kind: ``"box"`` (``size`` = half extents ``(ax, ay, az)``), ``"ellipsoid"`` (``size`` =
            radii ``(rx, ry, rz)``) or ``"frustum"`` (``size`` = ``(r_bottom, r_top, half_height)``;
            a capped cone frustum along local +Y from ``y = -h`` to ``y = +h``; a cylinder when
            ``r_bottom == r_top``).
        center: ``(3,)`` local origin in world coordinates.
        R_world_from_local: ``(3, 3)`` rotation (columns are the local axes in world coordinates).
        color1, color2: ``(3,)`` RGB in ``[0, 1]``.
        texture: one of ``TEX_PLAIN, TEX_STRIPES, TEX_CHECKER, TEX_BLOBS``.
        tex_freq: cycles per world unit.
        tex_axis: ``(3,)`` local stripe direction (unit).
        tex_waves: ``(3, 4)`` blob waves: rows ``(wx, wy, wz, phase)`` with unit ``w``.
        image_tex: index of an image texture in :attr:`Scene.textures` (``-1``: none). The image
            is projected along the local axis closest to the surface normal (tri-planar, nearest
            texel, wrapped), ``image_scale`` repeats per world unit, and tinted by
            ``0.5 + 0.5 color1``; it replaces ``texture``.
    """

    kind: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    R_world_from_local: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    color1: tuple[float, float, float] = (0.8, 0.8, 0.8)
    color2: tuple[float, float, float] = (0.2, 0.2, 0.2)
    texture: int = TEX_PLAIN
    tex_freq: float = 4.0
    tex_axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    tex_waves: tuple = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 1.0), (0.0, 0.0, 1.0, 2.0))
    image_tex: int = -1
    image_scale: float = 1.0
    deform: tuple = ()

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"Primitive.kind={self.kind!r} is not one of {_KINDS}")
        if self.deform:
            D = np.asarray(self.deform, dtype=np.float64)
            if D.shape != (3, 3) or not np.isfinite(D).all() or np.linalg.det(D) <= 0 \
                    or np.linalg.cond(D) > 20.0:
                raise ValueError(f"Primitive.deform={self.deform} must be a finite (3, 3) "
                                 "matrix with a positive determinant and condition number "
                                 "<= 20")
        s = self.size
        bad = (
            (min(s) < 0 or max(s[0], s[1]) <= 0 or s[2] <= 0)
            if self.kind == FRUSTUM
            else min(s) <= 0
        )
        if len(s) != 3 or bad:
            raise ValueError(f"Primitive.size={s} is not valid for kind {self.kind!r}")

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned bounding box ``(lo (3,), hi (3,))`` (conservative)."""
        if self.kind == FRUSTUM:
            r = max(self.size[0], self.size[1])
            half = np.array([r, self.size[2], r])
        else:
            half = np.asarray(self.size, dtype=np.float64)
        ext = np.abs(self.world_from_local_linear()) @ half
        c = np.asarray(self.center, dtype=np.float64)
        return c - ext, c + ext

    def interior_points(self, n: int, rng: np.random.Generator, shrink: float = 0.7) -> np.ndarray:
        """``(n, 3)`` world points strictly inside the primitive (scaled by ``shrink``)."""
        u = rng.uniform(-1.0, 1.0, size=(n, 3))
        if self.kind == BOX:
            local = u * np.asarray(self.size) * shrink
        elif self.kind == ELLIPSOID:
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1.0)
            local = u * np.asarray(self.size) * shrink
        else:
            r0, r1, h = self.size
            y = u[:, 1] * h * shrink
            rad = (0.5 * (r0 + r1) + 0.5 * (r1 - r0) / h * y) * shrink
            ang = rng.uniform(0.0, 2 * math.pi, size=n)
            rr = np.sqrt(rng.uniform(0.0, 1.0, size=n)) * rad
            local = np.stack([rr * np.cos(ang), y, rr * np.sin(ang)], axis=1)
        return local @ self.world_from_local_linear().T + np.asarray(self.center)

    def world_from_local_linear(self) -> np.ndarray:
        """``(3, 3)`` linear part ``R D`` of the local-to-world map (``R`` without a deform)."""
        R = np.asarray(self.R_world_from_local, dtype=np.float64)
        return R @ np.asarray(self.deform, dtype=np.float64) if self.deform else R


@dataclass(frozen=True)
class Environment:
    """Light, ground and backdrop of a scene (colours RGB in ``[0, 1]``).

    ``light_dir`` ``(3,)`` points *towards* the light (world, unit). ``backdrop_palette``
    ``(P, 3)`` colours the backdrop in ``P`` azimuthal panels starting at ``backdrop_offset``
    radians; ``horizon``/``zenith`` give its vertical gradient.

    Optional (defaults reproduce the version 1.0 renderer bit for bit): ``light_color`` RGB of
    the directional light and ``ambient_color`` of the ambient term; ``ground_tex`` /
    ``backdrop_tex`` image textures (indices into :attr:`Scene.textures`, ``-1`` none) mixed into
    the ground (``ground_tex_scale`` repeats per world unit) and the backdrop (wrapped around the
    azimuth ``backdrop_tex_repeats`` times); ``room = (hx, hz, height)`` replaces the ground and
    backdrop by the inside of the box ``[-hx, hx] x [0, height] x [-hz, hz]`` (the camera must be
    inside), its six surfaces (:data:`ROOM_SURFACES`) textured by ``room_tex`` (image indices,
    ``-1`` = the colour ``room_colors[k]``) at ``room_tex_scale`` repeats per world unit.
    """

    light_dir: tuple[float, float, float] = (0.3, 0.8, 0.5)
    ambient: float = 0.35
    ground1: tuple[float, float, float] = (0.55, 0.5, 0.45)
    ground2: tuple[float, float, float] = (0.35, 0.32, 0.3)
    ground_tile: float = 0.5
    ground_tint: tuple[float, float, float] = (0.2, 0.3, 0.2)
    ground_waves: tuple = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 1.0), (0.7, 0.0, 0.7, 2.0))
    ground_blob_freq: float = 0.4
    fog_dist: float = 8.0
    horizon: tuple[float, float, float] = (0.75, 0.75, 0.8)
    zenith: tuple[float, float, float] = (0.4, 0.5, 0.7)
    backdrop_palette: tuple = ((0.8, 0.6, 0.5), (0.5, 0.7, 0.6), (0.6, 0.6, 0.8))
    backdrop_offset: float = 0.0
    light_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient_color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ground_tex: int = -1
    ground_tex_scale: float = 0.5
    backdrop_tex: int = -1
    backdrop_tex_repeats: float = 2.0
    room: tuple[float, float, float] | None = None
    room_tex: tuple[int, ...] = (-1, -1, -1, -1, -1, -1)
    room_colors: tuple = ((0.6, 0.55, 0.5), (0.9, 0.9, 0.88), (0.7, 0.7, 0.65),
                          (0.65, 0.7, 0.7), (0.7, 0.65, 0.7), (0.72, 0.7, 0.6))
    room_tex_scale: float = 0.5


@dataclass(frozen=True)
class Scene:
    """An object (union of primitives) in an environment. World +Y is up, ground at ``y = 0``.

    ``textures``: image textures ``(T, T, 3)`` uint8 referenced by index from the primitives and
    the environment (empty: none). ``groups``: primitive indices of separate objects (empty: one
    object); rays are tested against a group only where they meet its bounding sphere, which
    makes scenes of many small objects (rooms) cheap to render."""

    category: str
    primitives: tuple[Primitive, ...]
    env: Environment = field(default_factory=Environment)
    textures: tuple = ()
    groups: tuple = ()

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """World bounding box of the object ``(lo (3,), hi (3,))``."""
        boxes = [p.aabb() for p in self.primitives]
        return np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)

    @property
    def center(self) -> np.ndarray:
        """``(3,)`` centre of the object's bounding box (world)."""
        lo, hi = self.aabb()
        return 0.5 * (lo + hi)

    @property
    def radius(self) -> float:
        """Half the diagonal of the object's bounding box."""
        lo, hi = self.aabb()
        return float(0.5 * np.linalg.norm(hi - lo))

    def interior_points(self, n_per_primitive: int, rng: np.random.Generator) -> np.ndarray:
        """``(P * n, 3)`` world points strictly inside the object (for tests and checks)."""
        return np.concatenate([p.interior_points(n_per_primitive, rng) for p in self.primitives])


# ----------------------------------------------------------------------------- intersections
def _packed(prims: list[Primitive], dtype: torch.dtype) -> dict[str, torch.Tensor]:
    def t(x):
        return torch.tensor(np.asarray(x, dtype=np.float64), dtype=dtype)

    # "R" is G with local = G^T (world - center) and world normal = G (local normal): the
    # rotation itself for an undeformed primitive (bit for bit), (R D)^-T for a deformed one
    return {
        "center": t([p.center for p in prims]),  # (K, 3)
        "R": t([p.R_world_from_local if not p.deform
                else np.linalg.inv(p.world_from_local_linear()).T for p in prims]),  # (K, 3, 3)
        "size": t([p.size for p in prims]),  # (K, 3)
    }


def _to_local(o: torch.Tensor, d: torch.Tensor, pk: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """World rays ``o (M|1, 3)``, ``d (M, 3)`` -> local ``(K, M|1, 3)``, ``(K, M, 3)``."""
    R = pk["R"]
    o_l = torch.einsum("kji,kmj->kmi", R, o[None] - pk["center"][:, None])
    d_l = torch.einsum("kji,mj->kmi", R, d)
    return o_l, d_l


def _safe(x: torch.Tensor, eps: float = 1e-9) -> torch.Tensor:
    return torch.where(x.abs() < eps, torch.full_like(x, eps), x)


def _hit_box(o, d, size):
    """Slab test. ``o (K,M|1,3)``, ``d (K,M,3)``, ``size (K,3)`` -> ``t (K,M)``, ``n (K,M,3)``."""
    a = size[:, None, :]
    inv = 1.0 / _safe(d)
    t1 = (-a - o) * inv
    t2 = (a - o) * inv
    tlo = torch.minimum(t1, t2)
    thi = torch.maximum(t1, t2)
    tmin, axis = tlo.max(dim=-1)
    tmax = thi.min(dim=-1).values
    hit = (tmax >= tmin) & (tmin > _EPS)
    t = torch.where(hit, tmin, torch.full_like(tmin, _INF))
    n = torch.zeros_like(d)
    sgn = -torch.sign(torch.gather(d, -1, axis[..., None]))
    n.scatter_(-1, axis[..., None], sgn)
    return t, n


def _hit_ellipsoid(o, d, size):
    r = size[:, None, :]
    os_, ds = o / r, d / r
    a = (ds * ds).sum(-1)
    b = 2.0 * (os_ * ds).sum(-1)
    c = (os_ * os_).sum(-1) - 1.0
    disc = b * b - 4.0 * a * c
    t = (-b - torch.sqrt(disc.clamp_min(0.0))) / (2.0 * a)
    hit = (disc >= 0) & (t > _EPS)
    t = torch.where(hit, t, torch.full_like(t, _INF))
    p = o + t.clamp(max=1e6)[..., None] * d
    n = p / (r * r)
    return t, n


def _hit_frustum(o, d, size):
    r0, r1, h = size[:, 0, None], size[:, 1, None], size[:, 2, None]  # (K, 1)
    rm, k = 0.5 * (r0 + r1), 0.5 * (r1 - r0) / h
    ox, oy, oz = o.unbind(-1)
    dx, dy, dz = d.unbind(-1)
    q = rm + k * oy
    e = k * dy
    A = _safe(dx * dx + dz * dz - e * e)
    B = 2.0 * (ox * dx + oz * dz - q * e)
    C = ox * ox + oz * oz - q * q
    disc = B * B - 4.0 * A * C
    sq = torch.sqrt(disc.clamp_min(0.0))
    inf = torch.full_like(A, _INF)
    best = inf
    n_best = torch.zeros_like(d)
    for root in ((-B - sq) / (2.0 * A), (-B + sq) / (2.0 * A)):
        y = oy + root * dy
        rad = rm + k * y
        ok = (disc >= 0) & (root > _EPS) & (y.abs() <= h) & (rad >= 0) & (root < best)
        best = torch.where(ok, root, best)
        px, pz = ox + root * dx, oz + root * dz
        n_side = torch.stack([px, -k * rad, pz], dim=-1)
        n_best = torch.where(ok[..., None], n_side, n_best)
    for sign, rcap in ((-1.0, r0), (1.0, r1)):
        tc = (sign * h - oy) / _safe(dy)
        px, pz = ox + tc * dx, oz + tc * dz
        ok = (tc > _EPS) & (px * px + pz * pz <= rcap * rcap) & (tc < best)
        best = torch.where(ok, tc, best)
        n_cap = torch.zeros_like(d)
        n_cap[..., 1] = sign
        n_best = torch.where(ok[..., None], n_cap, n_best)
    return best, n_best


_HIT = {BOX: _hit_box, ELLIPSOID: _hit_ellipsoid, FRUSTUM: _hit_frustum}


def _intersect(scene: Scene, o: torch.Tensor, d: torch.Tensor, dtype) -> dict[str, torch.Tensor]:
    """Closest object hit of rays ``o (M|1,3)``, ``d (M,3)`` (``d`` unit).

    Returns ``t (M,)`` (inf where missed), ``idx (M,)`` primitive index, ``n (M,3)`` world unit
    normal, ``p_local (M,3)`` hit point in the primitive's local frame. Only rays that meet the
    object's bounding sphere are tested against the primitives.
    """
    M = d.shape[0]
    out = {
        "t": torch.full((M,), _INF, dtype=dtype),
        "idx": torch.zeros(M, dtype=torch.long),
        "n": torch.zeros((M, 3), dtype=dtype),
        "p_local": torch.zeros((M, 3), dtype=dtype),
    }
    groups = scene.groups or (tuple(range(len(scene.primitives))),)
    for group in groups:
        if len(groups) == 1:
            center, radius = scene.center, scene.radius
        else:
            boxes = [scene.primitives[i].aabb() for i in group]
            lo = np.min([b[0] for b in boxes], axis=0)
            hi = np.max([b[1] for b in boxes], axis=0)
            center, radius = 0.5 * (lo + hi), float(0.5 * np.linalg.norm(hi - lo))
        c = torch.tensor(center, dtype=dtype)
        oc = o - c
        b = (oc * d).sum(-1)
        cc = (oc * oc).sum(-1) - (radius * 1.01) ** 2
        near = ((b * b - cc) >= 0) & ((b < 0) | (cc < 0))
        sel = torch.nonzero(near.expand(M)).squeeze(1)
        if sel.numel() == 0:
            continue
        o_s = o if o.shape[0] == 1 else o[sel]
        res = _intersect_all(scene, o_s, d[sel], dtype, group)
        if len(groups) == 1:
            for k, v in res.items():
                out[k][sel] = v
            continue
        closer = res["t"] < out["t"][sel]
        upd = sel[closer]
        for k, v in res.items():
            out[k][upd] = v[closer]
    return out


def _intersect_all(scene: Scene, o: torch.Tensor, d: torch.Tensor, dtype,
                   group: tuple[int, ...]) -> dict:
    ts, ns, ps, order = [], [], [], []
    for kind in _KINDS:
        ids = [i for i in group if scene.primitives[i].kind == kind]
        if not ids:
            continue
        pk = _packed([scene.primitives[i] for i in ids], dtype)
        o_l, d_l = _to_local(o, d, pk)
        t, n_l = _HIT[kind](o_l, d_l, pk["size"])
        p_l = o_l + t.clamp(max=1e6)[..., None] * d_l
        n_w = torch.einsum("kij,kmj->kmi", pk["R"], n_l)
        ts.append(t)
        ns.append(n_w)
        ps.append(p_l)
        order.extend(ids)
    t = torch.cat(ts)
    tmin, j = t.min(dim=0)
    n = torch.cat(ns).gather(0, j[None, :, None].expand(1, -1, 3))[0]
    p = torch.cat(ps).gather(0, j[None, :, None].expand(1, -1, 3))[0]
    idx = torch.tensor(order)[j]
    n = n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return {"t": tmin, "idx": idx, "n": n, "p_local": p}


# ---------------------------------------------------------------------------------- shading
def _tex_mask(kind, p, freq, axis, waves):
    """Per-pixel texture selector in ``{0, 1}`` (float). All inputs gathered per pixel."""
    two_pi = 2.0 * math.pi
    f = freq[:, None]
    stripes = torch.sin(two_pi * f[:, 0] * (p * axis).sum(-1) + 0.3) > 0
    ph = p * f * two_pi + torch.tensor([0.4, 1.1, 2.3], dtype=p.dtype)
    checker = (torch.sin(ph).prod(-1)) > 0
    w = waves[..., :3]  # (M, 3, 3)
    arg = two_pi * f * torch.einsum("mkj,mj->mk", w, p) + waves[..., 3]
    blobs = torch.sin(arg).sum(-1) > 0.4
    rings = torch.sin(two_pi * f[:, 0] * p.norm(dim=-1)) > 0.2
    out = torch.zeros_like(stripes)
    out = torch.where(kind == TEX_RINGS, rings, out)
    out = torch.where(kind == TEX_STRIPES, stripes, out)
    out = torch.where(kind == TEX_CHECKER, checker, out)
    out = torch.where(kind == TEX_BLOBS, blobs, out)
    return out.to(p.dtype)


def _lookup(atlas: torch.Tensor, tid: torch.Tensor | int, u: torch.Tensor,
            v: torch.Tensor) -> torch.Tensor:
    """Nearest texel of textures ``atlas (K, T, T, 3)`` at wrapped coordinates ``u, v (M,)``
    (one period = one texture) of texture ``tid`` (``(M,)`` or an int) -> ``(M, 3)``."""
    T = atlas.shape[1]
    iu = torch.floor(u * T).long() % T
    iv = torch.floor(v * T).long() % T
    if isinstance(tid, int):
        return atlas[tid][iv, iu]
    return atlas[tid.clamp_min(0), iv, iu]


def _atlas(scene: Scene, dtype: torch.dtype) -> torch.Tensor | None:
    if not scene.textures:
        return None
    arr = np.stack([np.asarray(t, dtype=np.uint8) for t in scene.textures])
    if arr.ndim != 4 or arr.shape[1] != arr.shape[2] or arr.shape[3] != 3:
        raise ValueError(f"Scene.textures must be square (T, T, 3) images of one size, got "
                         f"{arr.shape}")
    return torch.from_numpy(arr).to(dtype) / 255.0


def _need_atlas(atlas: torch.Tensor | None, idx: int, what: str) -> torch.Tensor:
    if atlas is None or not 0 <= idx < atlas.shape[0]:
        n = 0 if atlas is None else atlas.shape[0]
        raise ValueError(f"{what}={idx} but the scene has {n} textures")
    return atlas


def _backdrop(d: torch.Tensor, env: Environment, atlas: torch.Tensor | None = None
              ) -> torch.Tensor:
    dt = d.dtype
    up = d[:, 1].clamp(-1.0, 1.0)
    hor = torch.tensor(env.horizon, dtype=dt)
    zen = torch.tensor(env.zenith, dtype=dt)
    g = (up * 1.5).clamp(0.0, 1.0)[:, None]
    base = hor * (1 - g) + zen * g
    pal = torch.tensor(np.asarray(env.backdrop_palette), dtype=dt)
    P = pal.shape[0]
    az = torch.atan2(d[:, 0], d[:, 2]) + math.pi + env.backdrop_offset
    panel = torch.floor(az / (2 * math.pi / P)).long() % P
    wall = (up < 0.35).to(dt)[:, None]
    band = (torch.sin(up * 40.0) > 0.6).to(dt)[:, None] * 0.15
    wall_color = pal[panel]
    if env.backdrop_tex >= 0:
        atlas = _need_atlas(atlas, env.backdrop_tex, "Environment.backdrop_tex")
        u = az / (2 * math.pi) * env.backdrop_tex_repeats
        v = (0.35 - up) * env.backdrop_tex_repeats / math.pi
        wall_color = 0.35 * wall_color + 0.65 * _lookup(atlas, env.backdrop_tex, u, v)
    return base * (1 - 0.6 * wall) + wall_color * 0.6 * wall - band * wall


def _room_hit(env: Environment, o: torch.Tensor, d: torch.Tensor, atlas: torch.Tensor | None):
    """Rays from ``o (1, 3)`` inside the room box -> exit ``t (M,)``, inward normal ``(M, 3)``
    and albedo ``(M, 3)`` of the room surface they meet."""
    hx, hz, hh = (float(x) for x in env.room)
    dt = d.dtype
    lo = torch.tensor([-hx, 0.0, -hz], dtype=dt)
    hi = torch.tensor([hx, hh, hz], dtype=dt)
    if not bool(((o[0] > lo) & (o[0] < hi)).all()):
        raise ValueError(f"camera centre {o[0].tolist()} is outside the room "
                         f"[-{hx}, {hx}] x [0, {hh}] x [-{hz}, {hz}]")
    dd = _safe(d)
    t_axis = torch.where(dd > 0, (hi - o) / dd, (lo - o) / dd)  # (M, 3) exits per axis
    t, axis = t_axis.min(dim=-1)
    pos = (d.gather(-1, axis[:, None])[:, 0] > 0).long()
    # surface index in ROOM_SURFACES: axis 1 -> floor (0) / ceiling (1); 0 -> -x / +x; 2 -> -z / +z
    surf = torch.where(axis == 1, pos, torch.where(axis == 0, 2 + pos, 4 + pos))
    n = torch.zeros_like(d)
    n.scatter_(-1, axis[:, None], -torch.sign(d.gather(-1, axis[:, None])))
    p = o + t[:, None] * d
    u = torch.where(axis == 0, p[:, 2], p[:, 0])
    v = torch.where(axis == 1, p[:, 2], -p[:, 1])
    cols = torch.tensor(np.asarray(env.room_colors, dtype=np.float64), dtype=dt)
    albedo = cols[surf]
    tex = torch.tensor([int(x) for x in env.room_tex])
    if bool((tex >= 0).any()):
        for k in tex.tolist():
            if k >= 0:
                _need_atlas(atlas, k, "Environment.room_tex")
        tid = tex[surf]
        s = env.room_tex_scale
        img = _lookup(atlas, tid, u * s, v * s)
        albedo = torch.where((tid >= 0)[:, None], img * (0.6 + 0.4 * albedo), albedo)
    return t, n, albedo


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """Run torch on one intra-op thread inside the block (restored afterwards)."""
    n = torch.get_num_threads()
    if n != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if n != 1:
            torch.set_num_threads(n)


def render_view(
    scene: Scene, camera: Cameras, dtype: torch.dtype = torch.float32
) -> tuple[np.ndarray, np.ndarray]:
    """Render one view.

    Args:
        scene: the :class:`Scene` (world +Y up).
        camera: a single camera (batch shape ``()`` or ``(1,)``), OpenCV ``cam_from_world``.

    Returns:
        ``rgb`` ``(H, W, 3)`` uint8 and ``mask`` ``(H, W)`` bool (True on the object).

    Runs on one torch thread (small tensors: faster, and bit-reproducible whatever the caller's
    thread setting).
    """
    with single_thread():
        return _render_view(scene, camera, dtype)


def _render_view(scene: Scene, camera: Cameras, dtype: torch.dtype):
    if camera.batch_shape not in (torch.Size([]), torch.Size([1])):
        raise ValueError(
            f"render_view needs one camera, got batch shape {tuple(camera.batch_shape)}"
        )
    cam = camera.to(torch.float64)
    if cam.batch_shape:
        cam = cam[0]
    H, W = (int(x) for x in cam.image_hw.tolist())
    if H <= 0 or W <= 0:
        raise ValueError(f"camera.image_hw={(H, W)} must be positive")
    fx, fy = cam.focal_px.tolist()
    cx, cy = cam.principal_px.tolist()
    R = cam.R_cam_from_world
    C = cam.centers_world
    v, u = torch.meshgrid(
        torch.arange(H, dtype=torch.float64) + 0.5,
        torch.arange(W, dtype=torch.float64) + 0.5,
        indexing="ij",
    )
    d_cam = torch.stack([(u - cx) / fx, (v - cy) / fy, torch.ones_like(u)], dim=-1).reshape(-1, 3)
    d = d_cam @ R  # R^T applied to column vectors
    d = (d / d.norm(dim=-1, keepdim=True)).to(dtype)
    o = C.to(dtype)[None]
    env = scene.env

    atlas = _atlas(scene, dtype)
    hit = _intersect(scene, o, d, dtype)
    t_obj = hit["t"]
    dy = d[:, 1]
    if env.room is not None:
        t_gnd, n_room, albedo_room = _room_hit(env, o, d, atlas)
    else:
        t_gnd = torch.where(dy < -1e-6, -o[0, 1] / _safe(dy), torch.full_like(dy, _INF))
        t_gnd = torch.where(t_gnd > 0, t_gnd, torch.full_like(dy, _INF))
    is_obj = t_obj < t_gnd
    is_gnd = (~is_obj) & torch.isfinite(t_gnd)

    # albedo and normal
    prim = scene.primitives
    c1 = torch.tensor(np.asarray([p.color1 for p in prim]), dtype=dtype)[hit["idx"]]
    c2 = torch.tensor(np.asarray([p.color2 for p in prim]), dtype=dtype)[hit["idx"]]
    tk = torch.tensor([p.texture for p in prim])[hit["idx"]]
    tf = torch.tensor([p.tex_freq for p in prim], dtype=dtype)[hit["idx"]]
    ta = torch.tensor(np.asarray([p.tex_axis for p in prim]), dtype=dtype)[hit["idx"]]
    tw = torch.tensor(np.asarray([p.tex_waves for p in prim]), dtype=dtype)[hit["idx"]]
    m = _tex_mask(tk, hit["p_local"], tf, ta, tw)[:, None]
    albedo_obj = c1 * (1 - m) + c2 * m
    itex = torch.tensor([p.image_tex for p in prim])[hit["idx"]]
    if bool((itex >= 0).any()):
        for k in sorted({p.image_tex for p in prim if p.image_tex >= 0}):
            _need_atlas(atlas, k, "Primitive.image_tex")
        Rk = torch.tensor(np.asarray([p.world_from_local_linear() for p in prim]), dtype=dtype)
        # local direction of the normal, (R D)^T n: picks the projection axis (a box face's)
        n_l = torch.einsum("mji,mj->mi", Rk[hit["idx"]], hit["n"])
        ax = n_l.abs().argmax(dim=-1)
        sc = torch.tensor([p.image_scale for p in prim], dtype=dtype)[hit["idx"]][:, None]
        pl = hit["p_local"] * sc
        u = torch.where(ax == 0, pl[:, 2], pl[:, 0])
        v = torch.where(ax == 1, pl[:, 2], -pl[:, 1])
        img = _lookup(atlas, itex, u, v)
        albedo_obj = torch.where((itex >= 0)[:, None], img * (0.5 + 0.5 * c1), albedo_obj)
    n_obj = hit["n"]
    n_obj = torch.where(((n_obj * d).sum(-1) > 0)[:, None], -n_obj, n_obj)

    tg = t_gnd.clamp(max=1e6)
    pg = o + tg[:, None] * d
    gx, gz = pg[:, 0], pg[:, 2]
    tile = env.ground_tile
    chk = ((torch.floor(gx / tile) + torch.floor(gz / tile)) % 2).to(dtype)[:, None]
    # fade the checker to its mean where a pixel's footprint nears a tile (cheap anti-aliasing)
    footprint = tg / (min(fx, fy) * (-dy).clamp_min(0.05))
    contrast = (1.0 - footprint / (0.5 * tile)).clamp(0.0, 1.0)[:, None]
    chk = 0.5 + (chk - 0.5) * contrast
    gw = torch.tensor(np.asarray(env.ground_waves), dtype=dtype)
    garg = 2 * math.pi * env.ground_blob_freq * (pg @ gw[:, :3].T) + gw[:, 3]
    gblob = (torch.sin(garg).sum(-1) > 0.5).to(dtype)[:, None]
    g1, g2 = torch.tensor(env.ground1, dtype=dtype), torch.tensor(env.ground2, dtype=dtype)
    albedo_gnd = g1 * (1 - chk) + g2 * chk
    albedo_gnd = albedo_gnd * (1 - 0.35 * gblob) + torch.tensor(env.ground_tint, dtype=dtype) * (
        0.35 * gblob
    )
    if env.ground_tex >= 0:
        _need_atlas(atlas, env.ground_tex, "Environment.ground_tex")
        s = env.ground_tex_scale
        albedo_gnd = 0.3 * albedo_gnd + 0.7 * _lookup(atlas, env.ground_tex, gx * s, gz * s)
    n_bg = torch.tensor([0.0, 1.0, 0.0], dtype=dtype)
    if env.room is not None:
        albedo_gnd, n_bg = albedo_room, n_room

    n = torch.where(is_obj[:, None], n_obj, n_bg)
    albedo = torch.where(is_obj[:, None], albedo_obj, albedo_gnd)
    t_hit = torch.where(is_obj, t_obj, tg)
    lit = is_obj | is_gnd

    L = torch.tensor(env.light_dir, dtype=dtype)
    L = L / L.norm()
    ndl = (n * L).sum(-1).clamp_min(0.0)
    shadow = torch.ones_like(ndl)
    sel = torch.nonzero(lit & (ndl > 0)).squeeze(1)
    if sel.numel():
        ps = o + t_hit[sel, None] * d[sel] + 1e-3 * n[sel]
        sh = _intersect(scene, ps, L.expand(sel.numel(), 3).contiguous(), dtype)
        shadow[sel] = torch.where(torch.isfinite(sh["t"]), 0.0, 1.0).to(dtype)
    if tuple(env.light_color) == (1.0, 1.0, 1.0) and tuple(env.ambient_color) == (1.0, 1.0, 1.0):
        shade = env.ambient + (1 - env.ambient) * ndl * shadow
        color = albedo * shade[:, None]
    else:
        lc = torch.tensor(env.light_color, dtype=dtype)
        ac = torch.tensor(env.ambient_color, dtype=dtype)
        color = albedo * (env.ambient * ac + (1 - env.ambient) * (ndl * shadow)[:, None] * lc)

    bg = _backdrop(d, env, atlas)
    fog = (1.0 - torch.exp(-t_hit.clamp(max=1e6) / env.fog_dist))[:, None]
    fog = torch.where(is_obj[:, None], torch.zeros_like(fog), fog)
    if env.room is not None:
        fog = torch.zeros_like(fog)
    color = color * (1 - fog) + bg * fog
    color = torch.where(lit[:, None], color, bg)

    rgb = (color.clamp(0.0, 1.0) * 255.0 + 0.5).to(torch.uint8).reshape(H, W, 3).numpy()
    mask = is_obj.reshape(H, W).numpy()
    return rgb, mask
