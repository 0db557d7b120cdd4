"""CO3Dv2 ``frame_annotations.jgz`` (one sequence) -> ``NamedCameras``.

The file is a gzipped JSON list of frame dicts; each has ``sequence_name``, ``frame_number``,
``image {path, size [H, W]}`` and ``viewpoint {R, T, focal_length, principal_point,
intrinsics_format}`` in the PyTorch3D convention (row vectors, +X left, +Y up). Intrinsics are
``ndc_isotropic`` (CO3Dv2: ``s = min(H, W) / 2``) or ``ndc_norm_image_bounds`` (CO3Dv1:
``s = (W/2, H/2)``): ``f_px = f_ndc * s``, ``p_px = (W/2, H/2) - p_ndc * s``.
Frames are sorted by ``frame_number``; names are the image file basenames.
"""

from __future__ import annotations

import gzip
import json
import zlib
from pathlib import Path, PurePosixPath
from typing import Any

import torch

from quacamfm.geometry.cameras import pytorch3d_to_opencv

from ._text import require_file
from .named import NamedCameras, cameras_from_arrays, validated

__all__ = ["read_co3d_sequence", "load_frame_annotations", "co3d_sequence_names", "read_jgz"]


def read_jgz(path: str | Path) -> Any:
    """Decode a gzipped JSON file (CO3D ``*.jgz``); errors name ``path``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"annotation file not found: {path}")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, EOFError, zlib.error, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a gzipped JSON file: {exc}") from None


def load_frame_annotations(path: str | Path) -> list[dict]:
    """The decoded list of frame dicts of a ``frame_annotations.jgz``."""
    path = require_file(path)
    data = read_jgz(path)
    if not isinstance(data, list):
        raise ValueError(f"{path}: expected a JSON list of frame annotations, got "
                         f"{type(data).__name__}")
    return data


def co3d_sequence_names(frames: list[dict]) -> list[str]:
    """Sorted distinct ``sequence_name`` values."""
    return sorted({str(f.get("sequence_name")) for f in frames if isinstance(f, dict)})


def read_co3d_sequence(path: str | Path, sequence: str | None = None) -> NamedCameras:
    """Cameras of one sequence of a CO3D ``frame_annotations.jgz``.

    ``sequence`` may be omitted only if the file holds a single sequence.
    """
    path = Path(path)
    frames = load_frame_annotations(path)
    seqs = co3d_sequence_names(frames)
    if sequence is None:
        if len(seqs) != 1:
            raise ValueError(f"{path}: holds {len(seqs)} sequences ({', '.join(seqs[:5])}"
                             f"{' ...' if len(seqs) > 5 else ''}); choose one with --sequence "
                             "NAME (the sequence argument in Python)")
        sequence = seqs[0]
    chosen = [(i, f) for i, f in enumerate(frames)
              if isinstance(f, dict) and str(f.get("sequence_name")) == sequence]
    if not chosen:
        raise ValueError(f"{path}: no frames of sequence {sequence!r} "
                         f"({len(seqs)} sequences, e.g. {', '.join(seqs[:3])})")
    chosen.sort(key=lambda x: (int(x[1].get("frame_number", x[0])), x[0]))
    names, R, T, focal, principal, hws = [], [], [], [], [], []
    for i, fr in chosen:
        where = f"{path}: frame {i} of sequence {sequence!r}"
        try:
            img = fr["image"]
            vp = fr["viewpoint"]
            name = PurePosixPath(str(img["path"])).name
            H, W = (float(v) for v in img["size"])
            Ri = torch.tensor(vp["R"], dtype=torch.float64)
            Ti = torch.tensor(vp["T"], dtype=torch.float64)
            f_ndc = torch.tensor(vp["focal_length"], dtype=torch.float64).reshape(-1)
            p_ndc = torch.tensor(vp.get("principal_point", [0.0, 0.0]),
                                 dtype=torch.float64).reshape(-1)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: malformed annotation ({type(exc).__name__}: {exc})"
                             ) from None
        where = f"{path}: image {name!r} of sequence {sequence!r}"
        if Ri.shape != (3, 3) or Ti.shape != (3,) or f_ndc.numel() not in (1, 2) or \
                p_ndc.numel() != 2:
            raise ValueError(f"{where}: viewpoint R (3,3), T (3,), focal_length (2,), "
                             "principal_point (2,) expected")
        fmt = vp.get("intrinsics_format", "ndc_isotropic")
        if fmt == "ndc_isotropic":
            s = torch.tensor([min(H, W) / 2.0] * 2, dtype=torch.float64)
        elif fmt == "ndc_norm_image_bounds":
            s = torch.tensor([W / 2.0, H / 2.0], dtype=torch.float64)
        else:
            raise ValueError(f"{where}: unknown intrinsics_format {fmt!r}")
        f_ndc = f_ndc.expand(2)
        names.append(name)
        R.append(Ri)
        T.append(Ti)
        focal.append(f_ndc * s)
        principal.append(torch.tensor([W / 2.0, H / 2.0], dtype=torch.float64) - p_ndc * s)
        hws.append((H, W))
        for key, v in (("R", Ri), ("T", Ti), ("focal_length", f_ndc), ("principal_point", p_ndc)):
            if not torch.isfinite(v).all():
                raise ValueError(f"{where}: viewpoint {key} contains NaN or infinite values")
    R_cv, t_cv = pytorch3d_to_opencv(torch.stack(R), torch.stack(T))
    named = NamedCameras(names, cameras_from_arrays(R_cv, t_cv, torch.stack(focal),
                                                    torch.stack(principal), hws),
                         meta={"source_format": "co3d", "sequence": sequence})
    return validated(named, path)
