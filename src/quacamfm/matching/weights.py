"""Load matcher weights shipped inside a wheel, checking every key (the upstream packages load
with ``strict=False``, which would silently leave a layer at its random initialisation)."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

__all__ = ["load_checked"]


def load_checked(module: torch.nn.Module, path: Any, prefix: str = "",
                 rename: Callable[[str], str] | None = None,
                 computed: tuple[str, ...] = (), unused: str | None = None) -> None:
    """Load the state dict at ``path`` into ``module``, every key accounted for.

    Args:
        path: a file (a ``pathlib.Path`` or an ``importlib.resources`` traversable).
        prefix: only keys starting with it are used, with it removed (``"matcher."``).
        rename: optional mapping of old key names to the module's names.
        computed: names of buffers the module computes from its configuration (not learned);
            they may be absent from the file and then keep their computed values.
        unused: a regular expression of keys in the file that the architecture does not have
            and that are dropped (left-overs of older versions, named by the caller).

    Raises:
        FileNotFoundError: no file at ``path`` (weights are never downloaded).
        ValueError: keys missing from the file or left over, naming a few and the file.
    """
    p = Path(str(path))
    if not p.is_file():
        raise FileNotFoundError(f"matcher weights not found: {p} (they ship inside the wheel; "
                                "reinstall the package)")
    state = torch.load(p, map_location="cpu", weights_only=True)
    if prefix:
        state = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    if rename is not None:
        state = {rename(k): v for k, v in state.items()}
    if unused is not None:
        state = {k: v for k, v in state.items() if not re.fullmatch(unused, k)}
    own = module.state_dict()
    missing = sorted(set(own) - set(state) - set(computed))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise ValueError(f"{p}: weights do not fit {type(module).__name__}: "
                         f"{len(missing)} missing (e.g. {missing[:3]}), "
                         f"{len(unexpected)} unexpected (e.g. {unexpected[:3]})")
    for name in computed:
        if name not in state:
            state[name] = own[name]
    module.load_state_dict(state, strict=True)
