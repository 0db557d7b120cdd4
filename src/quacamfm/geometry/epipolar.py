"""Two-view (epipolar) geometry of calibrated cameras: correspondences, intrinsics matrices,
fundamental matrices and Sampson errors.

Poses are OpenCV ``cam_from_world``; pixel coordinates have pixel centres at
``(col + 0.5, row + 0.5)`` (the datasets' intrinsics convention). For the pair (i, j) with
relative pose ``R_ji = R_j R_i^T``, ``t_ji = t_j - R_ji t_i`` the fundamental matrix is
``F = K_j^-T [t_ji/|t_ji|]_x R_ji K_i^-1`` and the Sampson error of a match ``(x_i, x_j)`` is
``(x_j^T F x_i)^2 / ((F x_i)_1^2 + (F x_i)_2^2 + (F^T x_j)_1^2 + (F^T x_j)_2^2)`` (px^2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

__all__ = ["MatchSet", "intrinsics_matrices", "skew", "fundamental_matrices", "sampson_errors"]


@dataclass
class MatchSet:
    """Correspondences of the usable pairs of one sample, padded to ``M`` matches per pair.

    Attributes:
        pairs: ``(P, 2)`` long, camera indices ``(i, j)`` with ``i < j``.
        x_i, x_j: ``(P, M, 2)`` pixel coordinates in image i and image j.
        mask: ``(P, M)`` bool, real (not padded) matches.
        num_frames: N.
    """

    pairs: torch.Tensor
    x_i: torch.Tensor
    x_j: torch.Tensor
    mask: torch.Tensor
    num_frames: int

    @property
    def num_pairs(self) -> int:
        return int(self.pairs.shape[0])

    @classmethod
    def from_lists(cls, matches: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]],
                   num_frames: int, min_matches: int = 1) -> MatchSet:
        """From ``{(i, j): (x_i (M_ij, 2), x_j (M_ij, 2))}``; pairs with fewer than
        ``min_matches`` are dropped. Camera indices must lie in ``[0, num_frames)``."""
        keep = []
        for (i, j), (a, b) in sorted(matches.items()):
            if not (0 <= i < num_frames and 0 <= j < num_frames and i != j):
                raise ValueError(f"match pair ({i}, {j}) is not a pair of distinct cameras in "
                                 f"[0, {num_frames})")
            a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
            if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
                raise ValueError(f"matches of pair ({i}, {j}) must be two (M, 2) arrays, got "
                                 f"{a.shape} and {b.shape}")
            if len(a) >= min_matches:
                keep.append((i, j, a, b))
        m = max((len(a) for _, _, a, _ in keep), default=0)
        P = len(keep)
        x_i = torch.zeros(P, m, 2, dtype=torch.float64)
        x_j = torch.zeros(P, m, 2, dtype=torch.float64)
        mask = torch.zeros(P, m, dtype=torch.bool)
        for p, (_, _, a, b) in enumerate(keep):
            x_i[p, : len(a)] = torch.from_numpy(a)
            x_j[p, : len(b)] = torch.from_numpy(b)
            mask[p, : len(a)] = True
        pairs = torch.tensor([[i, j] for i, j, _, _ in keep], dtype=torch.long).reshape(P, 2)
        return cls(pairs, x_i, x_j, mask, int(num_frames))


def intrinsics_matrices(focal_px: Any, principal_px: Any) -> torch.Tensor:
    """``focal_px (N, 2)`` (fx, fy), ``principal_px (N, 2)`` (cx, cy) -> ``K (N, 3, 3)``
    float64."""
    f = torch.as_tensor(focal_px, dtype=torch.float64)
    c = torch.as_tensor(principal_px, dtype=torch.float64)
    if f.ndim != 2 or f.shape[-1] != 2 or c.shape != f.shape:
        raise ValueError(f"focal_px and principal_px must both be (N, 2), got {tuple(f.shape)} "
                         f"and {tuple(c.shape)}")
    if not (torch.isfinite(f).all() and (f > 0).all() and torch.isfinite(c).all()):
        raise ValueError("focal_px must be finite and > 0, principal_px finite")
    K = torch.zeros(f.shape[0], 3, 3, dtype=torch.float64)
    K[:, 0, 0], K[:, 1, 1] = f[:, 0], f[:, 1]
    K[:, 0, 2], K[:, 1, 2], K[:, 2, 2] = c[:, 0], c[:, 1], 1.0
    return K


def skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([
        torch.stack([z, -v[..., 2], v[..., 1]], -1),
        torch.stack([v[..., 2], z, -v[..., 0]], -1),
        torch.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


def fundamental_matrices(R: torch.Tensor, t: torch.Tensor, K: torch.Tensor,
                         pairs: torch.Tensor) -> torch.Tensor:
    """``F`` of every pair (module docstring): ``R (B, N, 3, 3)`` cam_from_world, ``t (B, N, 3)``,
    ``K (N, 3, 3)``, ``pairs (P, 2)`` camera indices ``(i, j)`` -> ``(B, P, 3, 3)`` with
    ``x_j^T F x_i = 0`` for a true match (the baseline direction is normalised)."""
    dt = R.dtype
    i, j = pairs[:, 0], pairs[:, 1]
    R_ji = R[:, j] @ R[:, i].transpose(-1, -2)  # (B, P, 3, 3)
    t_ji = t[:, j] - (R_ji @ t[:, i, :, None])[..., 0]
    t_ji = t_ji / t_ji.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    E = skew(t_ji) @ R_ji
    Kinv = torch.linalg.inv(K.to(dt))
    return Kinv[j].transpose(-1, -2) @ E @ Kinv[i]


def sampson_errors(R: torch.Tensor, t: torch.Tensor, K: torch.Tensor,
                   matches: MatchSet) -> torch.Tensor:
    """Sampson errors (px^2) of every match under the poses.

    Args:
        R: ``(B, N, 3, 3)`` cam_from_world; t: ``(B, N, 3)``; K: ``(N, 3, 3)`` intrinsics.
        matches: the sample's :class:`MatchSet` (P pairs, M matches each).

    Returns ``(B, P, M)`` (padded entries are 0).
    """
    if matches.num_pairs == 0:
        return R.new_zeros(R.shape[0], 0, 0)
    dt = R.dtype
    F = fundamental_matrices(R, t, K, matches.pairs)  # (B, P, 3, 3)
    ones = torch.ones_like(matches.x_i[..., :1])
    xi = torch.cat([matches.x_i, ones], -1).to(dt)  # (P, M, 3)
    xj = torch.cat([matches.x_j, ones], -1).to(dt)
    Fx = xi @ F.transpose(-1, -2)  # (B, P, M, 3): F x_i
    Ftx = xj @ F  # F^T x_j
    num = (xj * Fx).sum(-1) ** 2
    den = Fx[..., 0] ** 2 + Fx[..., 1] ** 2 + Ftx[..., 0] ** 2 + Ftx[..., 1] ** 2
    err = num / den.clamp_min(1e-12)
    return err * matches.mask.to(dt)
