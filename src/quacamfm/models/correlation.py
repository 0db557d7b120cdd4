"""Cell-correlation embedding of the frame trunk (``ModelConfig.correlation = True``).

A token that carries a frame's own feature lets the trunk *recognise* what it sees; how the
viewpoint changed between two frames is in how their image contents *correspond*. This module
gives every frame token that comparison directly, from the same cached feature:

* the feature of frame i is read as its ``g x g`` grid of ``C``-channel cells (``PatchGrid``,
  ``D_feat = C g^2``, channel-major; always the full grid, ``patch_pool`` does not apply), already
  standardised by the trunk when it standardises;
* ``u_ip`` is cell p of frame i, centred over its channels and scaled to unit length;
* the correlation of frames i and j is the ``P x P`` matrix of cosines ``c_ij[p, q] = <u_ip,
  u_jq>`` (``P = g^2``), flattened row-major to ``P^2`` values in ``[-1, 1]``, computed at
  float32 or above even under autocast. It is unchanged by a gain and an offset per cell and by
  a rotation of the channel space common to all cells that keeps the all-ones direction (so
  that it commutes with the centring); when the cells of a frame move, its entries move with
  them. So it carries how the cells of two frames correspond more than what they look like,
  though a change of appearance outside those transformations does change it;
* the embedding added to frame i's token is

      ``RefMLP(c_i0) + mean_{j != i} PairMLP(c_ij)``

  (two-layer GELU MLPs of width ``d_model``; frame 0's own ``c_00`` is its self-similarity; with
  one frame the pair term is zero). ``c_i0`` ties frame i to the reference frame in whose
  coordinates its pose is predicted, the mean over the other frames tells it how it relates to
  the rest of the set.

Only the reference frame is singled out, so the embedding is equivariant to permutations of
frames 1..N-1, as the trunk is. It depends on the images only: computed once per sample in
:meth:`~quacamfm.models.velocity.FrameTokenTransformer.frame_tokens`, so it costs nothing per
time repeat, flow step or hypothesis. Cost per sample: ``N^2 P^2 C`` multiply-adds for the
correlations, ``N^2`` MLP rows for the pair term.
"""

from __future__ import annotations

import torch
from torch import nn

from quacamfm.configs.model import ModelConfig

from .patch_tokens import PatchGrid

__all__ = ["CellCorrelation", "cell_correlation"]


def cell_correlation(cells: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Cells ``(B, N, P, C)`` -> correlations ``(B, N, N, P * P)``: entry ``[b, i, j]`` is the
    row-major flattening of ``c_ij[p, q]``, the cosine between cell p of frame i and cell q of
    frame j after centring each cell over its channels (a constant cell gives zeros)."""
    if cells.ndim != 4:
        raise ValueError(f"cells must have shape (B, N, P, C), got {tuple(cells.shape)}")
    u = cells - cells.mean(dim=-1, keepdim=True)
    u = u / u.norm(dim=-1, keepdim=True).clamp_min(eps)
    B, N, P, _ = u.shape
    corr = torch.einsum("bipc,bjqc->bijpq", u, u)
    return corr.reshape(B, N, N, P * P)


def _mlp(n_in: int, d: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, d), nn.GELU(), nn.Linear(d, d))


class CellCorrelation(nn.Module):
    """``z (B, N, D_feat)`` -> ``(B, N, d_model)``, the embedding of the module docstring.

    Parameters, in this order (seeded models depend on it): ``ref_mlp`` and ``pair_mlp``, each
    ``Linear(P^2, d) -> GELU -> Linear(d, d)``."""

    def __init__(self, feat_dim: int, cfg: ModelConfig) -> None:
        super().__init__()
        self.grid = PatchGrid.from_config(feat_dim, cfg, "correlation=True", full=True)
        n_in = self.grid.num_patches ** 2
        self.ref_mlp = _mlp(n_in, cfg.d_model)
        self.pair_mlp = _mlp(n_in, cfg.d_model)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        wdt = self.ref_mlp[0].weight.dtype
        # the cosines at (at least) float32 even inside an autocast region (bf16 would be off by
        # ~1e-3); autocast lowers only the MLPs' matrix products
        with torch.autocast(device_type=z.device.type, enabled=False):
            cells = self.grid.cells(z)
            corr = cell_correlation(cells.to(torch.promote_types(cells.dtype, torch.float32)))
        corr = corr.to(wdt)  # (B, N, N, P^2)
        N = corr.shape[1]
        out = self.ref_mlp(corr[:, :, 0])  # (B, N, d): frame i against the reference frame
        if N > 1:
            pair = self.pair_mlp(corr)  # (B, N, N, d)
            own = torch.diagonal(pair, dim1=1, dim2=2).transpose(1, 2)  # (B, N, d), j = i
            out = out + (pair.sum(dim=2) - own) / (N - 1)
        return out
