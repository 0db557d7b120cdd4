"""The embedded model shipped inside the package (``quacamfm/assets``)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["ASSETS_DIR", "DEFAULT_CHECKPOINT", "default_checkpoint"]

ASSETS_DIR = Path(__file__).resolve().parents[1] / "assets"
#: file name of the embedded checkpoint
DEFAULT_CHECKPOINT = "quacamfm_cpu.pt"


def default_checkpoint(assets_dir: str | Path | None = None) -> Path:
    """The embedded checkpoint: ``assets/quacamfm_cpu.pt`` if present, else the only (or first
    by name) ``*.pt`` file in the assets folder; ``FileNotFoundError`` if there is none."""
    d = Path(assets_dir) if assets_dir is not None else ASSETS_DIR
    pref = d / DEFAULT_CHECKPOINT
    if pref.is_file():
        return pref
    found = sorted(d.glob("*.pt")) if d.is_dir() else []
    if not found:
        raise FileNotFoundError(
            f"no embedded checkpoint: {d} holds no {DEFAULT_CHECKPOINT} (or other *.pt file); "
            "pass --checkpoint RUN_DIR_or_FILE (train one with `quacamfm train`)")
    return found[0]
