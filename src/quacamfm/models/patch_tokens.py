"""Building blocks of the patch-token trunks (``ModelConfig.tokens = "patch"`` and ``"context"``).

* :class:`PatchGrid`: how the flat, channel-major image feature of a frame (``D_feat = C g^2``,
  ``models/backbones/wrapper.py``) is read as ``P`` cells of ``C`` channels (``P = g^2``, or
  ``k^2`` with ``cfg.patch_pool = k``, each cell then the mean of a ``g/k x g/k`` block).
* :func:`init_patch_embedding` / :func:`embed_patches`: the patch tokens
  ``Linear(LayerNorm(z_ij)) + pos_j + [i = 0] ref`` (parameters ``feat_norm``, ``feat_proj``,
  ``patch_pos``, ``ref_embed`` registered on the host module, so the patch trunk's state dict
  keeps its names).
* :func:`alternating_attention`: pre-norm encoder layers alternating frame-wise attention (the
  ``T`` tokens of each frame) and global attention (all ``N T`` tokens of a sample), starting
  frame-wise.
* :class:`ContextEncoder`: the image side of ``tokens = "context"``: the patch tokens of every
  frame plus one learnt summary token per frame through ``cfg.context_layers`` alternating
  layers; returns the projected, normed summary token of every frame ``(B, N, d_model)``.
  Computed once per sample (inside ``FrameTokenTransformer.frame_tokens``), so it costs nothing
  per time repeat, flow step or hypothesis.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from quacamfm.configs.model import ModelConfig

__all__ = [
    "PatchGrid",
    "ContextEncoder",
    "alternating_attention",
    "embed_patches",
    "encoder_layer",
    "init_patch_embedding",
    "reference_flag",
]


def encoder_layer(cfg: ModelConfig) -> nn.TransformerEncoderLayer:
    """One pre-norm GELU encoder layer of width ``d_model`` (``num_heads``, ``ffn_dim``,
    ``dropout``), batch first."""
    return nn.TransformerEncoderLayer(
        d_model=cfg.d_model,
        nhead=cfg.num_heads,
        dim_feedforward=cfg.ffn_dim,
        dropout=cfg.dropout,
        activation="gelu",
        batch_first=True,
        norm_first=True,
    )


def reference_flag(n: int, like: torch.Tensor) -> torch.Tensor:
    """``(N, 1)`` one-hot flag of frame 0, dtype/device of ``like``."""
    flag = torch.zeros(n, 1, dtype=like.dtype, device=like.device)
    flag[0] = 1.0
    return flag


@dataclass(frozen=True)
class PatchGrid:
    """The ``g x g`` grid of ``C``-channel cells of a flat feature, pooled to ``k x k``."""

    grid: int  # g
    pool: int  # k (= g without pooling)
    channels: int  # C

    @property
    def num_patches(self) -> int:
        return self.pool * self.pool

    @classmethod
    def from_config(cls, feat_dim: int, cfg: ModelConfig, user: str,
                    full: bool = False) -> PatchGrid:
        """Validated grid of ``cfg.feature_grid`` / ``cfg.patch_pool`` for a feature of size
        ``feat_dim`` (``user``, e.g. ``"tokens='patch'"``, names the setting in the errors);
        ``full=True``: all ``g x g`` cells, whatever ``patch_pool`` says."""
        g = int(cfg.feature_grid)
        if g < 2:
            raise ValueError(f"{user} needs feature_grid >= 2, got {g}")
        if feat_dim % (g * g):
            raise ValueError(
                f"{user} needs a feature of C * g * g values (C channels on the "
                f"{g} x {g} grid): feat_dim {feat_dim} is not divisible by g*g = {g * g}"
            )
        k = g if full else (int(getattr(cfg, "patch_pool", 0)) or g)
        if g % k:
            raise ValueError(f"patch_pool ({k}) must divide feature_grid ({g})")
        return cls(grid=g, pool=k, channels=feat_dim // (g * g))

    def cells(self, z: torch.Tensor) -> torch.Tensor:
        """``z (B, N, C g^2)`` (channel-major) -> cells ``(B, N, P, C)``, row-major."""
        B, N, _ = z.shape
        g, k, C = self.grid, self.pool, self.channels
        if k != g:  # average each (g/k x g/k) block of cells
            z = z.reshape(B, N, C, k, g // k, k, g // k).mean(dim=(4, 6))
        return z.reshape(B, N, C, k * k).transpose(-1, -2)


def init_patch_embedding(host: nn.Module, grid: PatchGrid, d: int) -> None:
    """Register the patch-token parameters on ``host``, in this order (seeded models depend on
    it): ``feat_norm`` (LayerNorm(C)), ``feat_proj`` (Linear(C, d)), ``patch_pos (P, d)``,
    ``ref_embed (d,)``."""
    host.feat_norm = nn.LayerNorm(grid.channels)
    host.feat_proj = nn.Linear(grid.channels, d)
    host.patch_pos = nn.Parameter(0.02 * torch.randn(grid.num_patches, d))
    host.ref_embed = nn.Parameter(0.02 * torch.randn(d))


def embed_patches(host: nn.Module, cells: torch.Tensor) -> torch.Tensor:
    """Cells ``(B, N, P, C)`` -> patch tokens ``Linear(LayerNorm(z_ij)) + pos_j + [i = 0] ref``
    ``(B, N, P, d)`` with the parameters of :func:`init_patch_embedding` on ``host``."""
    tok = host.feat_proj(host.feat_norm(cells)) + host.patch_pos
    return tok + reference_flag(cells.shape[1], tok)[:, :, None] * host.ref_embed


def alternating_attention(blocks: nn.ModuleList, x: torch.Tensor) -> torch.Tensor:
    """``x (B, N, T, d)`` through ``blocks``: block i attends within each frame's ``T`` tokens
    (i even) or over all ``N T`` tokens of the sample (i odd). Returns ``(B, N, T, d)``."""
    B, N, T, d = x.shape
    for i, layer in enumerate(blocks):
        if i % 2 == 0:  # frame-wise
            x = layer(x.reshape(B * N, T, d))
        else:  # global
            x = layer(x.reshape(B, N * T, d))
    return x.reshape(B, N, T, d)


class ContextEncoder(nn.Module):
    """Patch-token context of every frame, ``z (B, N, D_feat)`` -> ``(B, N, d_model)``.

    The tokens of frame i are one summary token ``s + [i = 0] ref`` followed by its P patch
    tokens (:func:`embed_patches`); they go through ``cfg.context_layers`` alternating
    frame-wise / global layers (:func:`alternating_attention`, width ``d_model``, ``num_heads``
    and ``ffn_dim`` of the trunk), and the output is ``Linear(LayerNorm(summary_i))``. Only
    ``ref`` tells frame 0 apart, so it is equivariant to permutations of frames 1..N-1.
    """

    def __init__(self, feat_dim: int, cfg: ModelConfig) -> None:
        super().__init__()
        n_layers = int(getattr(cfg, "context_layers", 4))
        if n_layers < 2:
            raise ValueError(f"tokens='context' needs context_layers >= 2, got {n_layers}")
        d = cfg.d_model
        self.patches = PatchGrid.from_config(feat_dim, cfg, "tokens='context'")
        init_patch_embedding(self, self.patches, d)
        self.summary_embed = nn.Parameter(0.02 * torch.randn(d))
        self.blocks = nn.ModuleList(encoder_layer(cfg) for _ in range(n_layers))
        self.norm = nn.LayerNorm(d)
        self.out_proj = nn.Linear(d, d)

    @property
    def num_patches(self) -> int:
        return self.patches.num_patches

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """``z (B, N, D_feat)`` (already standardised when the trunk standardises) ->
        ``(B, N, d_model)``."""
        tok = embed_patches(self, self.patches.cells(z))  # (B, N, P, d)
        B, N, _, d = tok.shape
        summ = self.summary_embed + reference_flag(N, self.ref_embed) * self.ref_embed  # (N, d)
        dt = torch.promote_types(tok.dtype, summ.dtype)
        x = torch.cat([summ.to(dt).expand(B, N, d)[:, :, None], tok.to(dt)], dim=2)
        x = alternating_attention(self.blocks, x)
        return self.out_proj(self.norm(x[:, :, 0]))
