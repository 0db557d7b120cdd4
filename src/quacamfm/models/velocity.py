"""Shared trunk of the pose models: per-frame tokens and a transformer over the frames of a sample.

:class:`FrameTokenTransformer` maps image features ``(B, N, D_feat)`` (plus an optional pose
input ``(B, N, P)`` and time ``(B,)``) to named per-frame outputs ``{name: (B, N, out)}``.
The token of frame i is

    ``Linear(concat(LayerNorm(z_i), ref_i)) + PoseMLP(pose_i) + TimeMLP(sinusoid(t))``

with ``z_i = feat_i``, or with ``cfg.feature_standardize`` ``z_i = (feat_i - mu) / sigma``: every
feature dimension standardised by its mean and std over the training frames (buffers set once by
the trainer with :meth:`FrameTokenTransformer.set_feature_statistics`, saved in the state dict).
A frozen CNN's pooled channels differ in scale by orders of magnitude and LayerNorm alone leaves
the small, viewpoint-dependent variations tiny; standardising them speeds up learning markedly
(README, "cpu preset").

with ``ref_i`` the one-hot reference indicator (1 for frame 0, the canonical reference, else 0)
on the last channel of the feature, as in the paper. The N tokens of a sample go through a
pre-norm ``nn.TransformerEncoder`` (no positional encoding: the frames are an unordered set
apart from the reference flag), then one MLP head per output. Any N >= 1 works; all samples of a
batch share N, so no attention mask is used.

QuacamFM (velocity field), the pose-regression and diffusion baselines all build this module,
so they are compared at equal capacity.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from quacamfm.configs.model import ModelConfig

__all__ = [
    "SinusoidalTimeEmbedding",
    "FrameTokenTransformer",
    "reference_indicator",
    "full_precision_dtype",
    "set_feature_statistics",
]


def full_precision_dtype(dtype: torch.dtype) -> torch.dtype:
    """``dtype`` promoted to at least float32 (bf16 / fp16 -> float32; float64 stays)."""
    return torch.promote_types(dtype, torch.float32)


def _full(x: torch.Tensor) -> torch.Tensor:
    return x.to(full_precision_dtype(x.dtype))


def reference_indicator(batch: int, n: int, like: torch.Tensor) -> torch.Tensor:
    """``(B, N, 1)`` one-hot flag of the reference frame (index 0), dtype/device of ``like``."""
    ind = torch.zeros(batch, n, 1, dtype=like.dtype, device=like.device)
    ind[:, 0] = 1.0
    return ind


class SinusoidalTimeEmbedding(nn.Module):
    """``t (B,)`` in [0, 1] -> ``(B, dim)``: sin/cos at geometric frequencies 1..1000 rad per unit
    time, followed by a 2-layer MLP."""

    def __init__(self, dim: int, num_freqs: int = 32, max_freq: float = 1000.0) -> None:
        super().__init__()
        self.register_buffer(
            "freqs",
            torch.exp(torch.linspace(0.0, math.log(max_freq), num_freqs)),
            persistent=False,
        )
        self.mlp = nn.Sequential(nn.Linear(2 * num_freqs, dim), nn.GELU(), nn.Linear(dim, dim))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        ang = t[:, None].to(self.freqs.dtype) * self.freqs
        return self.mlp(torch.cat([ang.sin(), ang.cos()], dim=-1))


class FrameTokenTransformer(nn.Module):
    """Frame tokens + transformer encoder + MLP heads (see the module docstring).

    Args:
        feat_dim: size D_feat of the per-frame image feature.
        pose_dim: size P of the per-frame pose input (0: no pose input, e.g. pose regression).
        out_dims: head name -> output size, e.g. ``{"rot": 3, "trans": 3}``.
        cfg: uses ``d_model``, ``num_layers``, ``num_heads``, ``ffn_dim``, ``dropout``.
        use_time: add the time embedding (``forward`` then requires ``t``).
    """

    def __init__(
        self,
        feat_dim: int,
        pose_dim: int,
        out_dims: dict[str, int],
        cfg: ModelConfig,
        use_time: bool = True,
    ) -> None:
        super().__init__()
        if feat_dim < 1:
            raise ValueError(f"feat_dim must be >= 1, got {feat_dim}")
        if pose_dim < 0:
            raise ValueError(f"pose_dim must be >= 0, got {pose_dim}")
        if not out_dims or any(int(v) < 1 for v in out_dims.values()):
            raise ValueError(f"out_dims must name at least one head of size >= 1, got {out_dims}")
        d = cfg.d_model
        self.feat_dim, self.pose_dim, self.use_time = int(feat_dim), int(pose_dim), use_time
        self.out_dims = {k: int(v) for k, v in out_dims.items()}
        self.standardize = bool(getattr(cfg, "feature_standardize", False))
        if self.standardize:
            self.register_buffer("feat_mean", torch.zeros(feat_dim))
            self.register_buffer("feat_std", torch.ones(feat_dim))
        self.feat_norm = nn.LayerNorm(feat_dim)
        self.feat_proj = nn.Linear(feat_dim + 1, d)  # + reference indicator on the last channel
        self.pose_embed = (
            nn.Sequential(nn.Linear(pose_dim, d), nn.GELU(), nn.Linear(d, d)) if pose_dim else None
        )
        self.time_embed = SinusoidalTimeEmbedding(d) if use_time else None
        layer = nn.TransformerEncoderLayer(
            d_model=d,
            nhead=cfg.num_heads,
            dim_feedforward=cfg.ffn_dim,
            dropout=cfg.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(
            layer, cfg.num_layers, norm=nn.LayerNorm(d), enable_nested_tensor=False
        )
        self.heads = nn.ModuleDict(
            {
                name: nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, size))
                for name, size in self.out_dims.items()
            }
        )

    def set_feature_statistics(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Set the per-dimension ``mean (D_feat,)`` and ``std (D_feat,)`` of the training features
        (only with ``cfg.feature_standardize``); ``std`` must be finite and positive."""
        if not self.standardize:
            raise RuntimeError("set_feature_statistics needs cfg.feature_standardize=True")
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(-1)
        if mean.shape != (self.feat_dim,) or std.shape != (self.feat_dim,):
            raise ValueError(f"feature statistics must have shape ({self.feat_dim},), got "
                             f"{tuple(mean.shape)} and {tuple(std.shape)}")
        if not (torch.isfinite(mean).all() and torch.isfinite(std).all() and (std > 0).all()):
            raise ValueError("feature statistics must be finite with std > 0")
        self.feat_mean.copy_(mean)
        self.feat_std.copy_(std)

    def frame_tokens(self, feats: torch.Tensor) -> torch.Tensor:
        """``feats (B, N, D_feat)`` -> image part of the frame tokens ``(B, N, d_model)``:
        ``Linear(concat(LayerNorm(z_i), ref_i))`` (``z_i`` the standardised feature with
        ``cfg.feature_standardize``, else ``feat_i``) with frame 0 flagged as the reference.

        It depends on the image features only, so callers that evaluate the network at many
        poses / times for the same images (time repeats in training, the steps and hypotheses
        of sampling) compute it once and pass it to :meth:`forward_tokens`."""
        if feats.ndim != 3 or feats.shape[-1] != self.feat_dim:
            raise ValueError(
                f"feats must have shape (B, N, {self.feat_dim}), got {tuple(feats.shape)}"
            )
        B, N, _ = feats.shape
        if N < 1:
            raise ValueError("feats has no frames (N = 0)")
        if self.standardize:
            feats = (feats - self.feat_mean.to(feats)) / self.feat_std.to(feats)
        x = torch.cat([self.feat_norm(feats), reference_indicator(B, N, feats)], dim=-1)
        return self.feat_proj(x)

    def forward_tokens(
        self,
        tok: torch.Tensor,
        pose: torch.Tensor | None = None,
        t: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Image tokens ``(B, N, d_model)`` from :meth:`frame_tokens` (+ pose and time) ->
        ``{name: (B, N, out)}``."""
        if tok.ndim != 3 or tok.shape[-1] != self.feat_proj.out_features:
            raise ValueError(
                f"tok must have shape (B, N, {self.feat_proj.out_features}), got {tuple(tok.shape)}"
            )
        B, N, _ = tok.shape
        wdt = self.feat_proj.weight.dtype  # inputs in the weights' dtype; autocast lowers matmuls
        if self.pose_embed is not None:
            if pose is None or pose.shape != (B, N, self.pose_dim):
                got = None if pose is None else tuple(pose.shape)
                raise ValueError(f"pose must have shape ({B}, {N}, {self.pose_dim}), got {got}")
            tok = tok + self.pose_embed(pose.to(wdt))
        if self.time_embed is not None:
            if t is None or t.shape != (B,):
                got = None if t is None else tuple(t.shape)
                raise ValueError(f"t must have shape ({B},), got {got}")
            # the sinusoids see t at full precision (a bf16 t is off by up to 2e-3, i.e. by up
            # to 2 rad at the highest frequency); autocast lowers only the matrix products
            tok = tok + self.time_embed(t.to(full_precision_dtype(wdt)))[:, None, :]
        h = self.encoder(tok)
        # outputs leave the network at (at least) float32, whatever autocast ran inside
        return {name: _full(head(h)) for name, head in self.heads.items()}

    def forward(
        self,
        feats: torch.Tensor,
        pose: torch.Tensor | None = None,
        t: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """``feats (B, N, D_feat)``, ``pose (B, N, P)``, ``t (B,)`` -> ``{name: (B, N, out)}``.
        Frame 0 of every sample is flagged as the reference."""
        return self.forward_tokens(self.frame_tokens(feats), pose, t)


def set_feature_statistics(model: nn.Module, mean: torch.Tensor, std: torch.Tensor) -> int:
    """Set the feature statistics of every standardising :class:`FrameTokenTransformer` inside
    ``model``; returns how many were set (``ValueError`` if none standardises)."""
    nets = [m for m in model.modules() if isinstance(m, FrameTokenTransformer) and m.standardize]
    if not nets:
        raise ValueError("the model has no FrameTokenTransformer with feature_standardize=True")
    for net in nets:
        net.set_feature_statistics(mean, std)
    return len(nets)
