"""Source distribution of the flow: random poses drawn from a caller-supplied generator."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..geometry.quaternion import quat_exp

__all__ = ["PosePrior", "check_prior_scale"]


@dataclass(frozen=True)
class PosePrior:
    """The paper's prior: ``q0 = Exp(theta0)`` with ``theta0 ~ N(0, rot_std^2 I3)`` (XYZW) and
    ``tau0 ~ N(0, trans_std^2 I3)``."""

    rot_std: float = 1.0
    trans_std: float = 1.0

    def sample(
        self,
        shape: tuple[int, ...],
        generator: torch.Generator,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
        scale: float = 1.0,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw ``(q0 (*shape, 4) XYZW, tau0 (*shape, 3))``. The generator is required so that every
        draw is reproducible; it must live on ``device``.

        ``scale`` multiplies both draws (``q0 = Exp(scale * theta0)``, ``tau0 = scale * tau0``)
        for sampling nearer the prior's centre: 1 is the paper's prior, 0 starts every camera at
        the identity and the origin. The same generator state gives the same ``theta0, tau0``
        at every scale. Training always uses 1."""
        if not isinstance(generator, torch.Generator):
            raise TypeError("PosePrior.sample needs a torch.Generator (seeded by the caller)")
        scale = check_prior_scale(scale)
        theta = (
            torch.randn((*shape, 3), generator=generator, dtype=dtype, device=device)
            * (self.rot_std * scale)
        )
        tau = (
            torch.randn((*shape, 3), generator=generator, dtype=dtype, device=device)
            * (self.trans_std * scale)
        )
        return quat_exp(theta), tau


def check_prior_scale(scale: float) -> float:
    """``scale`` as a float in [0, 1]; ``ValueError`` naming the value otherwise (above 1 would
    start outside the region the flow was trained from)."""
    try:
        s = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"prior scale must be a number in [0, 1], got {scale!r}") from None
    if not math.isfinite(s) or not 0.0 <= s <= 1.0:
        raise ValueError(f"prior scale must be in [0, 1], got {scale!r}")
    return s
