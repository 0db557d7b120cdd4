"""A toy scene for learning tests of the trunk's token modes: per-frame features that are a
random linear map of the camera pose on a g x g grid of c channels (channel-major, as the
backbone writes them), and a short Adam run that returns the mean loss of the first and last
10 steps."""

from __future__ import annotations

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
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    batch = {"features": feats, "R_cam_from_world": R, "t_cam_from_world": t}
    losses = []
    for _ in range(steps):
        loss, _ = model.compute_loss(batch, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return sum(losses[:10]) / 10, sum(losses[-10:]) / 10
