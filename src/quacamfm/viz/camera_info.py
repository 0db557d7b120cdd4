"""Per-camera provenance and confidence facts, checked and worded for the viewer.

A method may say, per camera, how far to trust it: one dict per camera with any of

====================  ============================================================
``"provenance"``      ``"geometry"`` (registered by the reconstruction) or ``"flow"``
                      (placed by the learned flow); see :data:`PROVENANCES`
``"inliers"``         inlier correspondences (non-negative integer)
``"matches"``         correspondences before verification (non-negative integer)
``"reproj_px"``       mean reprojection error, pixels (non-negative)
``"spread_deg"``      the flow's spread over its hypotheses, degrees (non-negative)
====================  ============================================================

Other keys are shown as ``key: value``; ``None`` (or NaN) means unknown and is not shown.
"""

from __future__ import annotations

import json
from typing import Any

from quacamfm.io.named import plain_info

__all__ = ["PROVENANCES", "GLOSSARY", "camera_info_payload"]

#: provenance value -> how the page words it
PROVENANCES = {"geometry": "registered by geometry", "flow": "placed by the flow"}
_COUNTS = ("inliers", "matches")
_AMOUNTS = {"reproj_px": "reproj. {:.2f} px", "spread_deg": "spread {:.1f}\u00b0"}
#: what the short words of the facts mean (the page's legend)
GLOSSARY = ("inliers/matches: verified / all correspondences; reproj.: mean reprojection "
            "error; spread: the flow's spread over its hypotheses")


def _checked(d: dict[str, Any], where: str) -> dict[str, Any]:
    prov = d.get("provenance")
    if prov is not None and prov not in PROVENANCES:
        raise ValueError(f"{where}: unknown provenance {prov!r} (expected one of "
                         f"{sorted(PROVENANCES)})")
    for key in _COUNTS:
        v = d.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
            raise ValueError(f"{where}: {key!r} must be a non-negative integer, got {v!r}")
    for key in _AMOUNTS:
        v = d.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0):
            raise ValueError(f"{where}: {key!r} must be a non-negative number, got {v!r}")
    return d


def _facts(d: dict[str, Any]) -> list[str]:
    out = []
    if d.get("provenance") is not None:
        out.append(PROVENANCES[d["provenance"]])
    inl, mat = d.get("inliers"), d.get("matches")
    if inl is not None:
        out.append(f"{inl}/{mat} inliers" if mat is not None else f"{inl} inliers")
    elif mat is not None:
        out.append(f"{mat} matches")
    out += [fmt.format(d[k]) for k, fmt in _AMOUNTS.items() if d.get(k) is not None]
    known = {"provenance", *_COUNTS, *_AMOUNTS}
    for k, v in d.items():
        if k not in known and v is not None:
            text = f"{v:.4g}" if isinstance(v, float) else (
                v if isinstance(v, str) else json.dumps(v, separators=(",", ":")))
            out.append(f"{k}: {text}")
    return out


def camera_info_payload(info: list[dict] | None, names: list[str]) -> list[dict] | None:
    """``[{"prov": "geometry" | "flow" | None, "facts": [line, ...]}]`` per camera for the page,
    or None for ``info=None``. ``ValueError`` naming the camera and the value at fault for a
    list of the wrong length, a non-dict entry, an unknown provenance or a bad number."""
    if info is None:
        return None
    plain = plain_info(info, names, "cameras_info")
    out = []
    for name, d in zip(names, plain):
        d = _checked(d, f"cameras_info: image {name!r}")
        out.append({"prov": d.get("provenance"), "facts": _facts(d)})
    return out
