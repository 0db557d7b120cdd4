"""A toy scene for learning tests of the trunk's token modes: per-frame features that are a
random linear map of the camera pose on a g x g grid of c channels (channel-major, as the
backbone writes them), and a short Adam run that returns the mean loss of the first and last
10 steps; :func:`fit_losses`, the Adam loop on ``compute_loss`` that the learning tests share."""

from __future__ import annotations

from collections.abc import Callable

import torch

from quacamfm.geometry.canonical import to_reference_frame
from quacamfm.geometry.quaternion import quat_to_rotmat

#: grid side and channels of the toy features
GRID, CHANNELS = 2, 6


def toy_loss_drop(model: torch.nn.Module, steps: int = 120, seed: int = 0
                  ) -> tuple[float, float]:
    """Train ``model`` (feat_dim = CHANNELS * GRID**2) on the toy scene; ``(first, last)``."""
    S, N = 16, 3
    gen = torch.Generator().manual_seed(seed)
    q = torch.randn(S, N, 4, generator=gen)
    R = quat_to_rotmat(q / q.norm(dim=-1, keepdim=True))
    R, t = to_reference_frame(R, torch.randn(S, N, 3, generator=gen), ref=0)
    R, t = R.float(), t.float()
    W = torch.randn(12, CHANNELS * GRID * GRID, generator=gen) / 12 ** 0.5
    feats = torch.cat([R.flatten(-2), t], -1) @ W
    batch = {"features": feats, "R_cam_from_world": R, "t_cam_from_world": t}
    losses = fit_losses(model, batch, gen, steps, lr=3e-3)
    return sum(losses[:10]) / 10, sum(losses[-10:]) / 10


def fit_losses(model: torch.nn.Module, batch: dict, gen: torch.Generator, steps: int, lr: float,
               scheduler: Callable[[torch.optim.Optimizer], object] | None = None
               ) -> list[float]:
    """``steps`` Adam steps (rate ``lr``; ``scheduler(opt)`` builds an LR scheduler stepped
    after every step) on ``model.compute_loss(batch, gen)``; the loss of every step."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = None if scheduler is None else scheduler(opt)
    losses = []
    for _ in range(steps):
        loss, _ = model.compute_loss(batch, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if sched is not None:
            sched.step()
        losses.append(float(loss.detach()))
    return losses
