"""Backbone weight files: where they are looked for, how they are read, and how they are loaded.

``weights`` (the argument of every builder) is one of: ``None`` (the backbone's default: embedded
weights, or a default file name searched in ``$QUACAMFM_WEIGHTS_DIR``,
``~/.cache/quacamfm/weights`` and ``~/.cache/torch/hub/checkpoints``), ``"random"`` (seeded
random initialisation), ``"hub"`` (``dino_vits16`` only), or a path to a local file. A missing
file raises ``FileNotFoundError`` naming it.

:func:`load_weights` is the one loading step every builder shares: resolve the file, read it, map
its keys onto the model's, load strictly, and return the weights id stored in feature caches
(``"embedded:<sha256>"``, ``"file:<sha256>"`` or ``"random:seed=<s>"``).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

__all__ = [
    "KeyMap",
    "file_sha256",
    "load_state_dict_file",
    "load_weights",
    "resolve_weights_file",
    "seeded",
    "strict_load",
    "unwrap_state_dict",
    "weights_search_dirs",
]

#: ``(state dict read from the file, file path) -> state dict with the model's keys``
KeyMap = Callable[[dict[str, torch.Tensor], str], Mapping[str, torch.Tensor]]


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex SHA-256 of a file (used to tie caches to the exact weights)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            block = f.read(chunk)
            if not block:
                break
            h.update(block)
    return h.hexdigest()


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Run a block (a model's random initialisation) with the global torch RNG seeded,
    restoring the caller's RNG state after."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield


def weights_search_dirs() -> list[Path]:
    """Folders searched for a backbone's default weight file, in order."""
    dirs = []
    env = os.environ.get("QUACAMFM_WEIGHTS_DIR")
    if env:
        dirs.append(Path(env))
    dirs.append(Path.home() / ".cache" / "quacamfm" / "weights")
    dirs.append(Path(torch.hub.get_dir()) / "checkpoints")
    return dirs


def resolve_weights_file(
    name: str,
    weights: str | os.PathLike | None,
    default_files: Sequence[str] = (),
    hint: str = "",
) -> Path:
    """Path of a local weight file: ``weights`` itself, or (``weights=None``) the first of the
    backbone's ``default_files`` found in :func:`weights_search_dirs`. ``hint`` is appended to
    the list of alternatives in the error message."""
    if weights is not None:
        path = Path(weights).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"weights file for backbone '{name}' not found: {path}")
        return path
    if not default_files:
        raise FileNotFoundError(f"backbone '{name}' has no default weights file; pass weights=")
    tried = []
    for d in weights_search_dirs():
        for fname in default_files:
            cand = d / fname
            tried.append(str(cand))
            if cand.is_file():
                return cand
    raise FileNotFoundError(
        f"no weights file for backbone '{name}': looked for {', '.join(tried)}; pass "
        f"weights=<path to {default_files[0]}>, weights='random'{hint}"
    )


def load_state_dict_file(path: str | os.PathLike) -> dict[str, torch.Tensor]:
    """Load a state dict from ``.pth``/``.pt``/``.bin`` (torch) or ``.safetensors``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"weights file not found: {path}")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        return dict(load_file(str(path)))
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise ValueError(f"cannot read weights file {path}: {exc}") from exc
    if not isinstance(obj, Mapping):
        raise ValueError(f"weights file {path} holds a {type(obj).__name__}, not a state dict")
    return dict(obj)


def unwrap_state_dict(sd: Mapping[str, Any], path: str) -> dict[str, torch.Tensor]:
    """Pick the model dict out of a training checkpoint (teacher first) and strip the
    ``module.``/``backbone.``/``encoder.`` prefixes; non-tensor entries are dropped."""
    for key in ("teacher", "state_dict", "model", "student"):
        if key in sd and isinstance(sd[key], Mapping):
            sd = sd[key]
            break
    out = {}
    for k, v in sd.items():
        if not isinstance(v, torch.Tensor):
            continue
        changed = True
        while changed:
            changed = False
            for prefix in ("module.", "backbone.", "encoder."):
                if k.startswith(prefix):
                    k = k[len(prefix) :]
                    changed = True
        out[k] = v
    if not out:
        raise ValueError(f"weights file {path} contains no tensors")
    return out


def strict_load(model: nn.Module, sd: Mapping[str, torch.Tensor], name: str, path: str) -> None:
    """``model.load_state_dict(sd, strict=True)``, failing first with a ``ValueError`` that
    names the file and lists missing, unexpected and mis-shaped keys."""
    own = model.state_dict()
    missing = [k for k in own if k not in sd]
    unexpected = [k for k in sd if k not in own]
    bad = [
        f"{k} {tuple(sd[k].shape)} vs {tuple(own[k].shape)}"
        for k in own
        if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)
    ]
    if missing or unexpected or bad:
        raise ValueError(
            f"weights file {path} does not fit backbone '{name}': "
            f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}, "
            f"unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''}, "
            f"shape mismatch {bad[:5]}"
        )
    model.load_state_dict(sd, strict=True)


def _same_keys(sd: dict[str, torch.Tensor], path: str) -> dict[str, torch.Tensor]:
    return sd


def load_weights(
    model: nn.Module,
    name: str,
    weights: str | os.PathLike | None,
    *,
    seed: int,
    key_map: KeyMap = _same_keys,
    default_files: Sequence[str] = (),
    embedded: Callable[[], Path] | None = None,
    hint: str = "",
) -> str:
    """Load ``weights`` into ``model`` (strictly) and return the weights id.

    ``"random"`` keeps the model's (seeded) initialisation. A backbone with ``embedded`` weights
    (a function returning their path) uses them for ``None`` and ``"embedded"``; otherwise the
    file is found by :func:`resolve_weights_file` (``default_files`` for ``None``). The file's
    tensors go through ``key_map`` before :func:`strict_load`.
    """
    if weights == "random":
        return f"random:seed={seed}"
    if embedded is not None and (weights is None or weights == "embedded"):
        path, kind = embedded(), "embedded"
    else:
        path, kind = resolve_weights_file(name, weights, default_files, hint), "file"
    sd = key_map(load_state_dict_file(path), str(path))
    strict_load(model, sd, name, str(path))
    return f"{kind}:{file_sha256(path)}"
