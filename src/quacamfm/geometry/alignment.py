"""Similarity alignment of corresponding point sets (Umeyama 1991), pure torch, float64."""

from __future__ import annotations

import torch

__all__ = ["umeyama"]

_DT = torch.float64


def umeyama(
    src: torch.Tensor, dst: torch.Tensor, with_scale: bool = True
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Least-squares similarity ``dst ~ s R src + t`` (Umeyama 1991), ``R`` a proper rotation.

    Args:
        src, dst: ``(N, D)`` corresponding points.
        with_scale: fit ``s`` (else ``s = 1``).

    Returns:
        ``(s () , R (D, D), t (D,))`` float64. The reflection guard flips the sign of the
        smallest singular direction when ``det(U V^T) < 0`` so ``det R = +1``. If ``src`` has
        zero spread, ``s = 0`` (with scale), ``R = I`` and every point maps to ``mean(dst)``.
    """
    src = torch.as_tensor(src).to("cpu", _DT)
    dst = torch.as_tensor(dst).to("cpu", _DT)
    if src.ndim != 2 or src.shape != dst.shape or src.shape[0] < 1:
        raise ValueError(f"umeyama needs src, dst of the same shape (N, D), got "
                         f"{tuple(src.shape)} and {tuple(dst.shape)}")
    if not (torch.isfinite(src).all() and torch.isfinite(dst).all()):
        raise ValueError("umeyama: src or dst contains NaN or infinite values")
    n, d = src.shape
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = (xs**2).sum() / n
    if var_s <= 1e-300:
        s = torch.tensor(0.0 if with_scale else 1.0, dtype=_DT)
        R = torch.eye(d, dtype=_DT)
        return s, R, mu_d - s * mu_s
    cov = xd.T @ xs / n  # (D, D): sum dst_c src_c^T / n
    U, S, Vh = torch.linalg.svd(cov)
    sign = torch.ones(d, dtype=_DT)
    if torch.det(U) * torch.det(Vh) < 0:
        sign[-1] = -1.0
    R = U @ torch.diag(sign) @ Vh
    s = (S * sign).sum() / var_s if with_scale else torch.tensor(1.0, dtype=_DT)
    t = mu_d - s * (R @ mu_s)
    return s, R, t
