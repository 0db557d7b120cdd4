"""Diffusion: a PoseDiffusion-style DDPM without guidance on QuacamFM's backbone and trunk (a
baseline; :class:`~quacamfm.models.diffusion.DiffusionModel`)."""

from __future__ import annotations

from quacamfm.models.diffusion import DiffusionModel

from .posereg import build_trunk_predictor
from .spec import MethodSpec

__all__ = ["DIFFUSION"]

DIFFUSION = MethodSpec(
    name="diffusion",
    description="Diffusion: PoseDiffusion-style DDPM without guidance (100 steps, linear "
                "betas 1e-4..0.1, noise prediction), same backbone and trunk",
    build=build_trunk_predictor,
    arg="CHECKPOINT: a run directory or checkpoint file",
    model=DiffusionModel,
    config={"method": "diffusion"},
    checkpoint_of="diffusion",
)
