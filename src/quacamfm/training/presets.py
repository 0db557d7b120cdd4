"""Named training presets: ``paper``, ``cpu``, ``cpu_v2``, ``cpu_proc``, ``tiny``.

* ``paper``: the paper's setting (DINO ViT-S/16 fine-tuned, 224 px, bbox crops with jitter,
  transformer 8 layers / 8 heads / FFN 1024, d_model 512, 3..30 frames, bf16 on GPU, EMA,
  long schedule). The paper gives no lr / batch / schedule; the values are PoseDiffusion-like
  choices (AdamW 1e-4, 64 images per GPU, 200k steps).
* ``cpu``: EfficientNet-Lite0 (embedded ImageNet weights) frozen, the map after its blocks[4]
  pooled on a 4 x 4 grid at scales 1, 1/2, 1/3, standardised per dimension and cached once,
  160 px, transformer 4 layers d=256, at most 128 images per batch, ``optim.amp="auto"``: bf16
  autocast where the CPU has native bf16 (AVX512-BF16 / AMX; the development machine's, on
  which the README's run was trained, has), float32 elsewhere (bf16 is slower there; the chosen
  precision is printed), 25,000 steps (26 minutes on the 2-core development machine with both
  cores) on the synthetic dataset. Override with ``--steps`` / ``--set optim.lr=...`` /
  ``--set optim.amp=bf16|none``.
* ``cpu_v2``: the ``cpu`` preset with the image side compared across frames: a context encoder
  (``tokens="context"``) turns the 4 x 4 grid of every frame, pooled to 2 x 2 patch tokens, into
  one context vector per frame through 4 alternating frame-wise / global attention layers (once
  per sample), added to the frame token; 6,000 steps, the budget that fits about an hour on one
  thread of the 2-core development machine (no native bf16 there: float32). Meant for the
  procedural data (``quacamfm synth --preset proc``).
* ``cpu_proc``: the best recipe measured for the procedural data within the embedded model's
  90-minute training budget on the development machine (issue 17, ``Frame16k`` of
  ``docs/generalisation/budget.md``): the ``cpu`` preset's frame trunk (one token per frame, no
  context encoder, 2.4x cheaper per step than ``cpu_v2``) for 16,000 steps of at most 128
  images (77 minutes on one thread, float32). Meant for ``quacamfm synth --preset proc``; it is
  ``cpu_v2 --set model.tokens=frame --set model.patch_pool=0 --steps 16000``.
* ``tiny``: seconds, for tests: a tiny random CNN frozen with cached features, 32 px, one
  transformer layer of width 32.
"""

from __future__ import annotations

from collections.abc import Callable

from quacamfm.configs.model import ModelConfig
from quacamfm.configs.train import DataConfig, OptimConfig, TrainConfig

__all__ = ["PRESETS", "get_preset"]


def _paper() -> TrainConfig:
    return TrainConfig(
        model=ModelConfig(
            backbone="dino_vits16", backbone_weights=None, backbone_frozen=False,
            feature_grid=1, image_size=224, d_model=512, num_layers=8, num_heads=8,
            ffn_dim=1024, dropout=0.0, time_repeats=4,
        ),
        data=DataConfig(kind="co3d", n_range=(3, 30), images_per_batch=64, num_workers=8,
                        crop="bbox", augment=True, min_frames=50),
        # backbone_lr_scale=1: the whole backbone trains at the head's rate, as this preset did
        # before the scale existed
        optim=OptimConfig(lr=1e-4, weight_decay=0.05, warmup_steps=2000, total_steps=200_000,
                          grad_clip=1.0, ema_decay=0.9999, amp="bf16", backbone_lr_scale=1.0),
        log_every=50, ckpt_every=5000, cache_features=False,
    )


def _cpu() -> TrainConfig:
    return TrainConfig(
        model=ModelConfig(
            backbone="efficientnet_lite0", backbone_weights=None, backbone_frozen=True,
            backbone_layer="block4", feature_grid=4, feature_standardize=True, image_size=160,
            d_model=256, num_layers=4, num_heads=8, ffn_dim=1024, dropout=0.0, time_repeats=4,
        ),
        data=DataConfig(kind="synthetic", n_range=(3, 20), images_per_batch=128, num_workers=0,
                        crop="center", augment=False, min_frames=10),
        optim=OptimConfig(lr=3e-4, weight_decay=0.01, warmup_steps=300, total_steps=25000,
                          grad_clip=1.0, ema_decay=0.995, amp="auto"),
        log_every=25, ckpt_every=500, cache_features=True, device="cpu",
    )


def _cpu_v2() -> TrainConfig:
    cfg = _cpu()
    cfg.model = ModelConfig(
        backbone="efficientnet_lite0", backbone_weights=None, backbone_frozen=True,
        backbone_layer="block4", feature_grid=4, feature_standardize=True, image_size=160,
        tokens="context", patch_pool=2, context_layers=4,
        d_model=256, num_layers=4, num_heads=8, ffn_dim=1024, dropout=0.0, time_repeats=4,
    )
    cfg.optim = OptimConfig(lr=3e-4, weight_decay=0.01, warmup_steps=300, total_steps=6000,
                            grad_clip=1.0, ema_decay=0.995, amp="auto")
    return cfg


def _cpu_proc() -> TrainConfig:
    cfg = _cpu_v2()
    cfg.model.tokens, cfg.model.patch_pool = "frame", 0
    cfg.optim.total_steps = 16000
    return cfg


def _tiny() -> TrainConfig:
    return TrainConfig(
        model=ModelConfig(
            backbone="tiny_cnn", backbone_weights="random", backbone_frozen=True,
            feature_grid=1, feature_scales=(1.0,), image_size=32, d_model=32, num_layers=1,
            num_heads=2, ffn_dim=64, dropout=0.0, time_repeats=2,
        ),
        data=DataConfig(kind="synthetic", n_range=(3, 4), images_per_batch=8, num_workers=0,
                        crop="center", augment=False, min_frames=3),
        optim=OptimConfig(lr=1e-3, weight_decay=0.0, warmup_steps=2, total_steps=6,
                          grad_clip=1.0, ema_decay=0.9, amp="none"),
        log_every=1, ckpt_every=3, cache_features=True, device="cpu", tensorboard=False,
        progress=False,
    )


#: preset name -> factory of a fresh TrainConfig
PRESETS: dict[str, Callable[[], TrainConfig]] = {
    "paper": _paper, "cpu": _cpu, "cpu_v2": _cpu_v2, "cpu_proc": _cpu_proc, "tiny": _tiny,
}


def get_preset(name: str) -> TrainConfig:
    """A fresh copy of the named preset (``ValueError`` naming an unknown one)."""
    if name not in PRESETS:
        raise ValueError(f"unknown training preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]()
