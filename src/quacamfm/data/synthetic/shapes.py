"""Shape families ("categories") of the synthetic dataset and their random instances.

Every builder takes a ``numpy.random.Generator`` and returns the object's primitives in the world
frame (+Y up, resting on the ground ``y = 0``, roughly centred on the Y axis; sizes are in
"metres", heights about 0.5 to 1.5). Rotationally symmetric families (``SYMMETRIC_CATEGORIES``)
are solids of revolution about the world Y axis whose textures are horizontal bands only, so the
object alone does not determine the camera's azimuth (the background still does, as in CO3D).
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Callable

import numpy as np

from .render import (
    BOX,
    ELLIPSOID,
    FRUSTUM,
    TEX_BLOBS,
    TEX_CHECKER,
    TEX_PLAIN,
    TEX_STRIPES,
    Environment,
    Primitive,
    Scene,
)

__all__ = [
    "SEEN_CATEGORIES",
    "UNSEEN_CATEGORIES",
    "ALL_CATEGORIES",
    "SYMMETRIC_CATEGORIES",
    "build_object",
    "build_environment",
    "build_scene",
    "random_color",
    "random_unit",
    "rot_y",
]

Vec = tuple[float, float, float]


# ---------------------------------------------------------------------------------- helpers
def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_y(a: float) -> np.ndarray:
    """Rotation by ``a`` radians about the world +Y axis."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


_IDENT = np.eye(3)
#: local +Y (a frustum's axis) -> world +X / +Z
_Y_TO_X = _rot_z(-math.pi / 2)
_Y_TO_Z = _rot_x(math.pi / 2)


def random_color(rng: np.random.Generator, sat=(0.35, 0.9), val=(0.45, 0.95)) -> Vec:
    """An RGB colour of uniform hue and saturation / value uniform in ``sat`` / ``val``."""
    h = rng.uniform(0.0, 1.0)
    r, g, b = colorsys.hsv_to_rgb(h, rng.uniform(*sat), rng.uniform(*val))
    return (float(r), float(g), float(b))


def random_unit(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random unit 3-vector."""
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


_rot_y, _color, _unit = rot_y, random_color, random_unit


def _material(rng: np.random.Generator, textures=(TEX_PLAIN, TEX_STRIPES, TEX_CHECKER, TEX_BLOBS),
              banded: bool = False) -> dict:
    """Random material. ``banded``: horizontal bands / plain only (keeps Y-rotation symmetry)."""
    c1 = _color(rng)
    c2 = _color(rng)
    if banded:
        tex = int(rng.choice([TEX_PLAIN, TEX_STRIPES, TEX_STRIPES]))
        axis = (0.0, 1.0, 0.0)
    else:
        tex = int(rng.choice(textures))
        axis = tuple(float(x) for x in _unit(rng))
    waves = tuple(
        (*(float(x) for x in _unit(rng)), float(rng.uniform(0, 2 * math.pi))) for _ in range(3)
    )
    return {
        "color1": c1,
        "color2": c2,
        "texture": tex,
        "tex_freq": float(rng.uniform(2.0, 6.0)),
        "tex_axis": axis,
        "tex_waves": waves,
    }


def _prim(kind: str, center, size, R=_IDENT, **mat) -> Primitive:
    return Primitive(
        kind=kind,
        center=tuple(float(x) for x in center),
        size=tuple(float(x) for x in size),
        R_world_from_local=tuple(tuple(float(x) for x in row) for row in np.asarray(R)),
        **mat,
    )


def _plain(rng, color=None) -> dict:
    m = _material(rng, textures=(TEX_PLAIN,))
    if color is not None:
        m["color1"] = color
    return m


# ---------------------------------------------------------------------------------- builders
def _mug(rng):
    r = rng.uniform(0.28, 0.4)
    h = rng.uniform(0.6, 1.0)
    flare = rng.uniform(1.0, 1.2)
    body = _prim(FRUSTUM, (0, h / 2, 0), (r, r * flare, h / 2), **_material(rng))
    th = rng.uniform(0.04, 0.07)
    reach = rng.uniform(0.18, 0.3)
    y0, y1 = h * rng.uniform(0.15, 0.3), h * rng.uniform(0.7, 0.85)
    hm = _plain(rng)
    xr = r * flare * 0.95
    parts = [
        _prim(BOX, (xr + reach / 2, y1, 0), (reach / 2, th, th), **hm),
        _prim(BOX, (xr + reach / 2, y0, 0), (reach / 2, th, th), **hm),
        _prim(BOX, (xr + reach, (y0 + y1) / 2, 0), (th, (y1 - y0) / 2 + th, th), **hm),
    ]
    return [body, *parts]


def _chair(rng):
    w, d = rng.uniform(0.45, 0.65), rng.uniform(0.45, 0.65)
    hs, ts = rng.uniform(0.4, 0.6), rng.uniform(0.04, 0.08)
    leg = rng.uniform(0.025, 0.05)
    legm = _plain(rng)
    seat = _prim(BOX, (0, hs, 0), (w / 2, ts / 2, d / 2), **_material(rng))
    legs = [
        _prim(FRUSTUM, (sx * (w / 2 - leg), (hs - ts / 2) / 2, sz * (d / 2 - leg)),
              (leg, leg * rng.uniform(0.7, 1.0), (hs - ts / 2) / 2), **legm)
        for sx in (-1, 1) for sz in (-1, 1)
    ]
    hb = rng.uniform(0.35, 0.7)
    tilt = rng.uniform(0.0, 0.25)
    back = _prim(BOX, (0, hs + math.cos(tilt) * hb / 2, -d / 2 + 0.03 - math.sin(tilt) * hb / 2),
                 (w / 2, hb / 2, 0.03), R=_rot_x(-tilt), **_material(rng))
    return [seat, back, *legs]


def _car(rng):
    L, Wd, Hb = rng.uniform(1.1, 1.6), rng.uniform(0.55, 0.8), rng.uniform(0.22, 0.35)
    rw = rng.uniform(0.14, 0.22)
    body = _prim(BOX, (0, rw + Hb / 2, 0), (L / 2, Hb / 2, Wd / 2), **_material(rng))
    cl = L * rng.uniform(0.4, 0.6)
    cx = -L / 2 + cl / 2 + L * rng.uniform(0.08, 0.2)
    ch = rng.uniform(0.18, 0.3)
    cabin = _prim(BOX, (cx, rw + Hb + ch / 2, 0), (cl / 2, ch / 2, Wd / 2 * 0.85),
                  **_material(rng))
    tire = _plain(rng, color=(0.08, 0.08, 0.08))
    wheels = [
        _prim(FRUSTUM, (sx * L * 0.32, rw, sz * (Wd / 2)), (rw, rw, 0.06), R=_Y_TO_Z, **tire)
        for sx in (-1, 1) for sz in (-1, 1)
    ]
    lamp = _plain(rng, color=(1.0, 0.95, 0.5))
    lights = [
        _prim(ELLIPSOID, (L / 2, rw + Hb * 0.6, sz * Wd * 0.3), (0.03, 0.04, 0.06), **lamp)
        for sz in (-1, 1)
    ]
    return [body, cabin, *wheels, *lights]


def _lamp(rng):
    rb, hb = rng.uniform(0.2, 0.3), rng.uniform(0.04, 0.08)
    base = _prim(FRUSTUM, (0, hb / 2, 0), (rb, rb * 0.9, hb / 2), **_material(rng))
    hp = rng.uniform(0.4, 0.7)
    rp = rng.uniform(0.02, 0.035)
    pm = _plain(rng)
    pole = _prim(FRUSTUM, (0, hb + hp / 2, 0), (rp, rp, hp / 2), **pm)
    la, tilt = rng.uniform(0.3, 0.5), rng.uniform(0.5, 1.0)
    top = np.array([0, hb + hp, 0])
    axis = np.array([math.sin(tilt), math.cos(tilt), 0.0])
    arm = _prim(FRUSTUM, top + axis * la / 2, (rp, rp, la / 2), R=_rot_z(-tilt), **pm)
    joint = _prim(ELLIPSOID, top, (rp * 1.8,) * 3, **pm)
    end = top + axis * la
    hs = rng.uniform(0.12, 0.2)
    # shade: a cone whose narrow end sits on the arm and whose wide end points out and down
    stilt = tilt + rng.uniform(0.6, 1.2)
    out = np.array([math.sin(stilt), math.cos(stilt), 0.0])
    shade = _prim(FRUSTUM, end + out * hs * 0.8, (rng.uniform(0.15, 0.25), 0.05, hs),
                  R=_rot_z(-(stilt + math.pi)), **_material(rng))
    return [base, pole, joint, arm, shade]


def _vase(rng):
    rb, hb = rng.uniform(0.25, 0.4), rng.uniform(0.3, 0.5)
    body = _prim(ELLIPSOID, (0, hb, 0), (rb, hb, rb), **_material(rng, banded=True))
    rn, hn = rb * rng.uniform(0.3, 0.5), rng.uniform(0.15, 0.35)
    y = 2 * hb * 0.92
    neck = _prim(FRUSTUM, (0, y + hn / 2, 0), (rn, rn * rng.uniform(1.0, 1.6), hn / 2),
                 **_material(rng, banded=True))
    foot = _prim(FRUSTUM, (0, 0.03, 0), (rb * 0.5, rb * 0.5, 0.03), **_plain(rng))
    return [body, neck, foot]


def _bottle(rng):
    r, h = rng.uniform(0.14, 0.24), rng.uniform(0.45, 0.8)
    body = _prim(FRUSTUM, (0, h / 2, 0), (r, r, h / 2), **_material(rng, banded=True))
    hs = rng.uniform(0.08, 0.18)
    rn = r * rng.uniform(0.25, 0.4)
    shoulder = _prim(FRUSTUM, (0, h + hs / 2, 0), (r, rn, hs / 2), **_material(rng, banded=True))
    hn = rng.uniform(0.1, 0.25)
    neck = _prim(FRUSTUM, (0, h + hs + hn / 2, 0), (rn, rn, hn / 2), **_plain(rng))
    cap = _prim(FRUSTUM, (0, h + hs + hn + 0.03, 0), (rn * 1.15, rn * 1.15, 0.035), **_plain(rng))
    return [body, shoulder, neck, cap]


def _lshape(rng):
    a, b = rng.uniform(0.6, 1.0), rng.uniform(0.2, 0.35)
    h1 = rng.uniform(0.2, 0.4)
    h2 = rng.uniform(0.5, 1.0)
    d = rng.uniform(0.25, 0.45)
    base = _prim(BOX, (0, h1 / 2, 0), (a / 2, h1 / 2, d / 2), **_material(rng))
    tower = _prim(BOX, (-a / 2 + b / 2, h1 + h2 / 2, 0), (b / 2, h2 / 2, d / 2), **_material(rng))
    parts = [base, tower]
    if rng.uniform() < 0.6:
        c = rng.uniform(0.3, 0.6)
        parts.append(_prim(BOX, (a / 2 - b / 2, h1 / 2, d / 2 + c / 2), (b / 2, h1 / 2, c / 2),
                           **_material(rng)))
    return parts


def _teddy(rng):
    s = rng.uniform(0.8, 1.2)
    fur = _material(rng, textures=(TEX_PLAIN, TEX_BLOBS))
    acc = _plain(rng)
    rb = 0.25 * s
    body = _prim(ELLIPSOID, (0, 0.3 * s, 0), (rb, 0.3 * s, rb * 0.85), **fur)
    rh = 0.18 * s
    hy = 0.6 * s + rh * 0.8
    head = _prim(ELLIPSOID, (0, hy, 0), (rh, rh, rh), **fur)
    snout = _prim(ELLIPSOID, (0, hy - rh * 0.2, rh * 0.85), (rh * 0.45, rh * 0.35, rh * 0.35),
                  **acc)
    ears = [_prim(ELLIPSOID, (sx * rh * 0.75, hy + rh * 0.75, 0), (rh * 0.32, rh * 0.32, rh * 0.15),
                  **acc) for sx in (-1, 1)]
    arms = [_prim(ELLIPSOID, (sx * rb * 1.05, 0.4 * s, rb * 0.3), (0.07 * s, 0.17 * s, 0.07 * s),
                  R=_rot_x(-0.6) @ _rot_z(sx * 0.5), **fur) for sx in (-1, 1)]
    legs = [_prim(ELLIPSOID, (sx * rb * 0.55, 0.08 * s, rb * 0.6), (0.09 * s, 0.08 * s, 0.15 * s),
                  **fur) for sx in (-1, 1)]
    return [body, head, snout, *ears, *arms, *legs]


def _toyplane(rng):
    L = rng.uniform(1.0, 1.4)
    rf = rng.uniform(0.08, 0.13)
    hy = rng.uniform(0.35, 0.5)
    fus = _prim(ELLIPSOID, (0, hy, 0), (L / 2, rf, rf), **_material(rng))
    span, chord = rng.uniform(0.9, 1.4), rng.uniform(0.16, 0.25)
    wx = rng.uniform(-0.05, 0.1) * L
    wing = _prim(BOX, (wx, hy, 0), (chord / 2, 0.015, span / 2), **_material(rng))
    tail = _prim(BOX, (-L / 2 + 0.08, hy + rf + 0.08, 0), (0.07, 0.1, 0.012), **_plain(rng))
    stab = _prim(BOX, (-L / 2 + 0.08, hy + 0.02, 0), (0.06, 0.012, 0.22), **_plain(rng))
    stand = _prim(FRUSTUM, (0, (hy - rf) / 2, 0), (0.02, 0.02, (hy - rf) / 2), **_plain(rng))
    foot = _prim(FRUSTUM, (0, 0.02, 0), (0.18, 0.15, 0.02), **_plain(rng))
    return [fus, wing, tail, stab, stand, foot]


def _house(rng):
    w, d, h = rng.uniform(0.6, 1.0), rng.uniform(0.5, 0.8), rng.uniform(0.4, 0.7)
    walls = _prim(BOX, (0, h / 2, 0), (w / 2, h / 2, d / 2), **_material(rng))
    roof_m = _material(rng, textures=(TEX_PLAIN, TEX_STRIPES))
    # roof: a box rotated by 45 degrees about X, its ridge along X
    s = d / 2 / math.sqrt(2) * 1.05
    roof = _prim(BOX, (0, h, 0), (w / 2 * 1.05, s, s), R=_rot_x(math.pi / 4), **roof_m)
    door = _prim(BOX, (w * rng.uniform(-0.25, 0.25), h * 0.25, d / 2), (0.07, h * 0.25, 0.015),
                 **_plain(rng))
    parts = [walls, roof, door]
    if rng.uniform() < 0.7:
        cx = w * rng.uniform(0.15, 0.35) * rng.choice([-1, 1])
        parts.append(_prim(BOX, (cx, h + d * 0.35, -d * 0.1), (0.05, d * 0.25, 0.05),
                           **_plain(rng)))
    return parts


def _ball(rng):
    r = rng.uniform(0.25, 0.45)
    return [_prim(ELLIPSOID, (0, r, 0), (r, r, r), **_material(rng, banded=True))]


def _couch(rng):
    w, d = rng.uniform(1.0, 1.6), rng.uniform(0.5, 0.75)
    hs = rng.uniform(0.25, 0.4)
    m = _material(rng)
    seat = _prim(BOX, (0, hs / 2, 0), (w / 2, hs / 2, d / 2), **m)
    hb = rng.uniform(0.3, 0.5)
    back = _prim(BOX, (0, hs + hb / 2, -d / 2 + 0.08), (w / 2, hb / 2, 0.08), **m)
    ha = rng.uniform(0.1, 0.25)
    arms = [_prim(BOX, (sx * (w / 2 - 0.07), hs + ha / 2, 0), (0.07, ha / 2, d / 2), **m)
            for sx in (-1, 1)]
    cm = _material(rng)
    n = int(rng.integers(2, 4))
    cw = (w - 0.14) / n
    cushions = [_prim(BOX, (-w / 2 + 0.07 + cw * (i + 0.5), hs + 0.04, 0.03),
                      (cw / 2 * 0.95, 0.04, d / 2 * 0.8), **cm) for i in range(n)]
    return [seat, back, *arms, *cushions]


def _suitcase(rng):
    w, h, d = rng.uniform(0.4, 0.6), rng.uniform(0.55, 0.8), rng.uniform(0.18, 0.28)
    rw = 0.04
    case = _prim(BOX, (0, 2 * rw + h / 2, 0), (w / 2, h / 2, d / 2), **_material(rng))
    hm = _plain(rng, color=(0.1, 0.1, 0.1))
    top = 2 * rw + h
    hh = rng.uniform(0.1, 0.3)
    handle = [
        _prim(BOX, (sx * w * 0.2, top + hh / 2, -d * 0.3), (0.012, hh / 2, 0.012), **hm)
        for sx in (-1, 1)
    ] + [_prim(BOX, (0, top + hh, -d * 0.3), (w * 0.2 + 0.012, 0.02, 0.02), **hm)]
    wheels = [_prim(FRUSTUM, (sx * (w / 2 - 0.05), rw, -d / 2 + 0.04), (rw, rw, 0.015),
                    R=_Y_TO_X, **hm) for sx in (-1, 1)]
    strap = _prim(BOX, (0, 2 * rw + h * rng.uniform(0.3, 0.7), d / 2), (w / 2, 0.03, 0.01),
                  **_plain(rng))
    return [case, *handle, *wheels, strap]


def _robot(rng):
    bw, bh, bd = rng.uniform(0.3, 0.45), rng.uniform(0.35, 0.5), rng.uniform(0.2, 0.3)
    lh = rng.uniform(0.2, 0.35)
    lm = _plain(rng)
    legs = [_prim(BOX, (sx * bw * 0.25, lh / 2, 0), (0.05, lh / 2, 0.06), **lm) for sx in (-1, 1)]
    body = _prim(BOX, (0, lh + bh / 2, 0), (bw / 2, bh / 2, bd / 2), **_material(rng))
    hs = rng.uniform(0.1, 0.16)
    hy = lh + bh + hs
    head = _prim(BOX, (0, hy, 0), (hs, hs, hs * 0.9), **_material(rng))
    eye = _plain(rng, color=(0.95, 0.2, 0.1))
    eyes = [_prim(ELLIPSOID, (sx * hs * 0.45, hy + hs * 0.15, hs * 0.9), (0.03, 0.03, 0.02), **eye)
            for sx in (-1, 1)]
    aa = rng.uniform(0.2, 0.7)
    arms = [_prim(FRUSTUM, (sx * (bw / 2 + 0.05), lh + bh * 0.6, 0.1 * aa), (0.04, 0.035, 0.17),
                  R=_rot_x(aa * sx), **lm) for sx in (-1, 1)]
    antenna = _prim(ELLIPSOID, (hs * 0.5, hy + hs + 0.08, 0), (0.035, 0.035, 0.035), **eye)
    mast = _prim(FRUSTUM, (hs * 0.5, hy + hs + 0.04, 0), (0.01, 0.01, 0.04), **lm)
    return [*legs, body, head, *eyes, *arms, mast, antenna]


_BUILDERS: dict[str, Callable[[np.random.Generator], list[Primitive]]] = {
    "synth_mug": _mug,
    "synth_chair": _chair,
    "synth_car": _car,
    "synth_lamp": _lamp,
    "synth_vase": _vase,
    "synth_bottle": _bottle,
    "synth_lshape": _lshape,
    "synth_teddy": _teddy,
    "synth_toyplane": _toyplane,
    "synth_house": _house,
    "synth_ball": _ball,
    "synth_couch": _couch,
    "synth_suitcase": _suitcase,
    "synth_robot": _robot,
}

#: training ("seen") families
SEEN_CATEGORIES: tuple[str, ...] = (
    "synth_mug", "synth_chair", "synth_car", "synth_lamp", "synth_vase", "synth_bottle",
    "synth_lshape", "synth_teddy", "synth_toyplane", "synth_house",
)
#: held-out ("unseen") families
UNSEEN_CATEGORIES: tuple[str, ...] = ("synth_ball", "synth_couch", "synth_suitcase", "synth_robot")
#: fixed order; a family's index here seeds its sequences (stable under category selection)
ALL_CATEGORIES: tuple[str, ...] = SEEN_CATEGORIES + UNSEEN_CATEGORIES
#: solids of revolution about world +Y with banded textures (azimuth ambiguous from the object)
SYMMETRIC_CATEGORIES: tuple[str, ...] = ("synth_vase", "synth_bottle", "synth_ball")


def build_object(category: str, rng: np.random.Generator) -> list[Primitive]:
    """Random instance of ``category``: its primitives in the world frame (+Y up, on ``y = 0``)."""
    if category not in _BUILDERS:
        raise ValueError(f"unknown synthetic category {category!r}; known: {list(ALL_CATEGORIES)}")
    prims = _BUILDERS[category](rng)
    if category not in SYMMETRIC_CATEGORIES:
        # random yaw of the whole instance about the world Y axis
        R = _rot_y(rng.uniform(0, 2 * math.pi))
        prims = [
            Primitive(
                kind=p.kind,
                center=tuple(float(x) for x in R @ np.asarray(p.center)),
                size=p.size,
                R_world_from_local=tuple(
                    tuple(float(x) for x in row) for row in R @ np.asarray(p.R_world_from_local)
                ),
                color1=p.color1,
                color2=p.color2,
                texture=p.texture,
                tex_freq=p.tex_freq,
                tex_axis=p.tex_axis,
                tex_waves=p.tex_waves,
            )
            for p in prims
        ]
    return prims


def build_environment(rng: np.random.Generator) -> Environment:
    """Random light, ground and backdrop."""
    el, az = rng.uniform(math.radians(35), math.radians(75)), rng.uniform(0, 2 * math.pi)
    light = (math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az))
    n_panels = int(rng.integers(5, 10))
    waves = tuple(
        (float(math.cos(a)), 0.0, float(math.sin(a)), float(rng.uniform(0, 2 * math.pi)))
        for a in rng.uniform(0, 2 * math.pi, size=3)
    )
    return Environment(
        light_dir=tuple(float(x) for x in light),
        ambient=float(rng.uniform(0.25, 0.45)),
        ground1=_color(rng, sat=(0.05, 0.4), val=(0.45, 0.8)),
        ground2=_color(rng, sat=(0.05, 0.4), val=(0.2, 0.5)),
        ground_tile=float(rng.uniform(0.25, 0.6)),
        ground_tint=_color(rng, sat=(0.2, 0.6), val=(0.3, 0.7)),
        ground_waves=waves,
        ground_blob_freq=float(rng.uniform(0.3, 0.8)),
        fog_dist=float(rng.uniform(6.0, 12.0)),
        horizon=_color(rng, sat=(0.0, 0.2), val=(0.7, 0.95)),
        zenith=_color(rng, sat=(0.2, 0.5), val=(0.5, 0.85)),
        backdrop_palette=tuple(
            _color(rng, sat=(0.2, 0.7), val=(0.4, 0.9)) for _ in range(n_panels)
        ),
        backdrop_offset=float(rng.uniform(0, 2 * math.pi)),
    )


def build_scene(category: str, rng: np.random.Generator) -> Scene:
    """Random object instance of ``category`` in a random environment."""
    prims = build_object(category, rng)
    return Scene(category=category, primitives=tuple(prims), env=build_environment(rng))
