"""Set-up shared by the diagnostics scripts: work folder, dataset root and its categories, and
EfficientNet-Lite0 with forward hooks on some of timm's blocks."""
import json
import os
from pathlib import Path

W = os.environ.get("QUACAMFM_DIAG_DIR", "diag")  # work folder of these scripts
os.makedirs(W, exist_ok=True)
DATA = os.environ.get("QUACAMFM_DATA", "data/synth_default")
ROOT = Path(DATA)


def categories(split: str) -> list:
    """'seen' or 'unseen' categories of the synthetic dataset at ROOT."""
    meta = json.loads((ROOT / "synth_meta.json").read_text())
    return meta["params"][f"{split}_categories"]


def lite0_with_hooks(blocks, scales=(1.0,)):
    """(backbone, timm model, acts): acts['b<i>'] holds blocks[i]'s output after each forward."""
    from quacamfm.models.backbones import build_backbone

    bb = build_backbone("efficientnet_lite0", weights=None, frozen=True, grid=2, scales=scales,
                        input_size=160).eval()
    m = bb.trunk.model
    acts = {}
    for i in blocks:
        m.blocks[i].register_forward_hook(lambda mod, inp, out, i=i: acts.__setitem__(f"b{i}", out))
    return bb, m, acts
