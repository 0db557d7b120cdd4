"""Mutual nearest neighbours with Lowe's ratio test on unit descriptors (COLMAP's rule).

For unit-norm descriptors the angular distance is ``acos(<d_i, d_j>)``; a match ``i -> j``
is kept when ``j`` is the nearest neighbour of ``i`` and ``i`` the nearest of ``j`` (cross
check), the angle is below ``max_distance`` and the ratio of the nearest to the second
nearest angle is below ``max_ratio`` -- the test of COLMAP's SIFT brute-force matcher
(defaults 0.8 and 0.7 there), computed in blocks with torch so memory stays bounded.
"""

from __future__ import annotations

import numpy as np
import torch

from .base import Matches

__all__ = ["mutual_nn_ratio"]


def _best_two(a: torch.Tensor, b: torch.Tensor, block: int) -> tuple[torch.Tensor, ...]:
    """For each row of ``a``: best and second-best similarity to ``b`` and the best index."""
    best, second, arg = [], [], []
    k = min(2, b.shape[0])
    for s in range(0, a.shape[0], block):
        sim = a[s:s + block] @ b.T
        top = sim.topk(k, dim=1)
        best.append(top.values[:, 0])
        second.append(top.values[:, 1] if k > 1 else torch.full_like(top.values[:, 0], -1.0))
        arg.append(top.indices[:, 0])
    return torch.cat(best), torch.cat(second), torch.cat(arg)


def mutual_nn_ratio(desc_i: torch.Tensor, desc_j: torch.Tensor, max_ratio: float = 0.8,
                    max_distance: float = 0.7, block: int = 2048) -> Matches:
    """Matches between unit descriptors ``(M, D)`` and ``(K, D)`` (float32 tensors).

    Scores are ``1 - angle / max_distance`` (in (0, 1]); an empty side gives no matches.
    """
    if desc_i.shape[0] == 0 or desc_j.shape[0] == 0:
        return Matches.empty()
    with torch.inference_mode():
        b_i, s_i, a_i = _best_two(desc_i, desc_j, block)
        b_j, _, a_j = _best_two(desc_j, desc_i, block)
        ang_best = torch.arccos(b_i.clamp(-1.0, 1.0))
        ang_second = torch.arccos(s_i.clamp(-1.0, 1.0))
        rows = torch.arange(desc_i.shape[0])
        keep = (a_j[a_i] == rows) & (ang_best < max_distance)
        keep &= ang_best < max_ratio * ang_second
        idx_i = rows[keep]
        score = 1.0 - ang_best[keep] / max_distance
    return Matches(idx_i.numpy(), a_i[keep].numpy(), score.numpy().astype(np.float32))
