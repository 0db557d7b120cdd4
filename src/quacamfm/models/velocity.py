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

**Patch tokens** (``cfg.tokens = "patch"``, VGGT-style alternating attention). The feature of a
frame is the channel-major flattening of a ``g x g`` grid of ``C``-channel cells (``g =
cfg.feature_grid``, ``D_feat = C g^2``, see ``models/backbones/wrapper.py``), so the same cached
vector, standardised as above, is reshaped to the cells ``(g*g, C)`` (``cfg.patch_pool = k > 0``
first averages the grid down to ``k x k``). A frame then has P patch tokens (P = g^2, or k^2)
and one camera token:

    ``patch_ij = Linear(LayerNorm(z_ij)) + pos_ij + [i = 0] ref``
    ``camera_i = cam + [i = 0] ref + PoseMLP(pose_i) + TimeMLP(sinusoid(t))``

(``pos`` a learnt embedding per patch index, ``ref`` the learnt reference-frame embedding, ``cam``
the learnt camera-token embedding). The ``cfg.num_layers`` pre-norm encoder layers alternate
**frame-wise** attention (the P + 1 tokens of each frame among themselves) and **global**
attention (all N (P + 1) tokens of a sample), starting frame-wise: frame, global, frame, global
for 4 layers (``num_layers`` counts single attention layers, so both modes have the same number
of transformer layers and parameters up to the embeddings). The heads read the final-normed
camera token of every frame. Only ``ref`` tells frame 0 apart: the outputs are equivariant to
permutations of frames 1..N-1.

**Context tokens** (``cfg.tokens = "context"``). The trunk is the frame trunk above, with the
image part of the frame token enriched by a patch-token context computed once per sample:

    ``Linear(concat(LayerNorm(z_i), ref_i)) + Context(z)_i``

``Context`` (:class:`~quacamfm.models.patch_tokens.ContextEncoder`) tokenises every frame's cells
as in patch mode (same ``feature_grid`` / ``patch_pool``, position and reference embeddings), puts
a learnt summary token before them, runs ``cfg.context_layers`` alternating frame-wise / global
layers (width, heads and FFN of the trunk) and returns ``Linear(LayerNorm(summary_i))``. Pose and
time enter only the frame trunk, so the context is shared by all time repeats, flow steps and
hypotheses, and a step costs what a frame-mode step costs. Equivariant to permutations of
frames 1..N-1 as well.

**Relative features** (``cfg.feature_relative = True``, frame or context tokens). In place of
``LayerNorm(z_i)`` the frame token gets ``(z_i - mean_j z_j) / s``, with ``s`` the RMS of
``z_j - mean z`` over the sample's frames and channels: what differs between the frames, with
one scale per sample so that a frame that differs more keeps a larger input. A sample of one
frame gets zeros.

**Focal input** (``cfg.focal_input = True``, every token mode). The input of frame i is its
image feature followed by ``log(fx_i, fy_i)`` in NDC (``models/camera_input.py``), so
``feats`` is ``(B, N, D_feat + 2)``; the two channels are split off before standardisation and
``FocalMLP(log f_i)`` is added to the image part of the frame token (frame and context modes)
or to every patch token of the frame (patch mode). Computed once per sample, like the context.

**Cell correlations** (``cfg.correlation = True``, frame or context tokens). The image part of
the frame token also gets ``RefMLP(c_i0) + mean_{j != i} PairMLP(c_ij)``, where ``c_ij`` are the
cosines between the ``g x g`` cells of frames i and j
(:class:`~quacamfm.models.correlation.CellCorrelation`): how the frames' contents correspond,
not what they look like. Once per sample, as the context.

:meth:`FrameTokenTransformer.frame_tokens` returns the image part only, ``(B, N, d_model)``
(frame and context modes) or the patch tokens ``(B, N, P, d_model)`` (patch mode); both repeat
along the batch
with :func:`repeat_tokens` / ``repeat_interleave(K, dim=0)`` and go to
:meth:`FrameTokenTransformer.forward_tokens`.

QuacamFM (velocity field), the pose-regression and diffusion baselines all build this module,
so they are compared at equal capacity.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from quacamfm.configs.model import TOKEN_MODES, ModelConfig

from .camera_input import FOCAL_CHANNELS
from .correlation import CellCorrelation
from .patch_tokens import (
    ContextEncoder,
    PatchGrid,
    alternating_attention,
    embed_patches,
    encoder_layer,
    init_patch_embedding,
    reference_flag,
)

__all__ = [
    "SinusoidalTimeEmbedding",
    "FrameTokenTransformer",
    "reference_indicator",
    "relative_features",
    "full_precision_dtype",
    "repeat_tokens",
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


def repeat_tokens(tok: torch.Tensor, repeats: int) -> torch.Tensor:
    """``tok (B, ...)`` -> ``(repeats * B, ...)``, row ``r * B + b`` = ``tok[b]`` (``Tensor.repeat``
    along the batch, for frame tokens ``(B, N, d)`` and patch tokens ``(B, N, P, d)`` alike)."""
    return tok.repeat(int(repeats), *(1,) * (tok.ndim - 1))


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


def relative_features(z: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """``z (B, N, D)`` -> ``(z - mean_N z) / s``, ``s`` the RMS of ``z - mean_N z`` over each
    sample's frames and channels (``cfg.feature_relative``; zeros for N = 1)."""
    dz = z - z.mean(dim=1, keepdim=True)
    s = dz.pow(2).mean(dim=(1, 2), keepdim=True).sqrt()
    return dz / s.clamp_min(eps)


class FrameTokenTransformer(nn.Module):
    """Frame tokens + transformer encoder + MLP heads (see the module docstring).

    Args:
        feat_dim: size D_feat of the per-frame image feature (with ``cfg.focal_input`` the input
            has ``D_feat + 2`` channels, :attr:`in_dim`, see the module docstring).
        pose_dim: size P of the per-frame pose input (0: no pose input, e.g. pose regression).
        out_dims: head name -> output size, e.g. ``{"rot": 3, "trans": 3}``.
        cfg: uses ``d_model``, ``num_layers``, ``num_heads``, ``ffn_dim``, ``dropout``,
            ``feature_dropout``, ``feature_standardize``, ``tokens`` (and for ``"patch"`` /
            ``"context"``: ``feature_grid``, ``patch_pool``; for ``"context"``:
            ``context_layers``).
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
        self.focal_input = bool(getattr(cfg, "focal_input", False))
        #: channels of the per-frame input: the image feature, plus log(fx, fy) if focal_input
        self.in_dim = self.feat_dim + (FOCAL_CHANNELS if self.focal_input else 0)
        self.focal_embed = (
            nn.Sequential(nn.Linear(FOCAL_CHANNELS, d), nn.GELU(), nn.Linear(d, d))
            if self.focal_input else None
        )
        #: training-time dropout of the image-feature channels (None at p = 0: the model, its
        #: state dict and its random draws are then those of a model without the option)
        p_drop = float(getattr(cfg, "feature_dropout", 0.0))
        self.feat_drop = nn.Dropout(p_drop) if p_drop > 0 else None
        if self.standardize:
            self.register_buffer("feat_mean", torch.zeros(feat_dim))
            self.register_buffer("feat_std", torch.ones(feat_dim))
        self.tokens = str(getattr(cfg, "tokens", "frame"))
        if self.tokens not in TOKEN_MODES:
            raise ValueError(f"cfg.tokens must be one of {TOKEN_MODES}, got {self.tokens!r}")
        if self.tokens == "patch":
            self._init_patch_tokens(feat_dim, cfg)
        else:
            self.relative = bool(getattr(cfg, "feature_relative", False))
            if not self.relative:
                self.feat_norm = nn.LayerNorm(feat_dim)
            self.feat_proj = nn.Linear(feat_dim + 1, d)  # + reference indicator, last channel
        if self.tokens == "context":  # patch-token context added to the frame token
            self.context = ContextEncoder(feat_dim, cfg)
            self.num_patches = self.context.num_patches
        self.correlation = (
            CellCorrelation(feat_dim, cfg) if getattr(cfg, "correlation", False) else None
        )
        self.pose_embed = (
            nn.Sequential(nn.Linear(pose_dim, d), nn.GELU(), nn.Linear(d, d)) if pose_dim else None
        )
        self.time_embed = SinusoidalTimeEmbedding(d) if use_time else None
        if self.tokens != "patch":
            self.encoder = nn.TransformerEncoder(
                encoder_layer(cfg), cfg.num_layers, norm=nn.LayerNorm(d),
                enable_nested_tensor=False,
            )
        else:
            # layer i attends within each frame (i even) or over the whole sample (i odd)
            self.blocks = nn.ModuleList(encoder_layer(cfg) for _ in range(cfg.num_layers))
            self.final_norm = nn.LayerNorm(d)
        self.heads = nn.ModuleDict(
            {
                name: nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, size))
                for name, size in self.out_dims.items()
            }
        )

    def _init_patch_tokens(self, feat_dim: int, cfg: ModelConfig) -> None:
        self.patches = PatchGrid.from_config(feat_dim, cfg, "tokens='patch'")
        if cfg.num_layers < 2:
            raise ValueError(f"tokens='patch' needs num_layers >= 2, got {cfg.num_layers}")
        self.grid, self.patch_grid = self.patches.grid, self.patches.pool
        self.channels = self.patches.channels
        self.num_patches = self.patches.num_patches
        init_patch_embedding(self, self.patches, cfg.d_model)
        self.camera_embed = nn.Parameter(0.02 * torch.randn(cfg.d_model))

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
        """``feats (B, N, D_feat)`` (``(B, N, D_feat + 2)`` with ``cfg.focal_input``, whose
        embedding is then added as in the module docstring) -> image part of the frame tokens
        ``(B, N, d_model)``:
        ``Linear(concat(LayerNorm(z_i), ref_i))`` (``z_i`` the standardised feature with
        ``cfg.feature_standardize``, else ``feat_i``) with frame 0 flagged as the reference.
        With ``cfg.tokens="patch"``: the patch tokens ``(B, N, P, d_model)``,
        ``Linear(LayerNorm(z_ij)) + pos_j + [i = 0] ref`` (module docstring). With
        ``cfg.tokens="context"``: ``(B, N, d_model)``, the frame-mode tokens plus the output of
        the patch-token context encoder (which runs here, once). With ``cfg.correlation``: plus
        the cell-correlation embedding (``models/correlation.py``), also once.

        It depends on the image features only, so callers that evaluate the network at many
        poses / times for the same images (time repeats in training, the steps and hypotheses
        of sampling) compute it once and pass it to :meth:`forward_tokens`."""
        if feats.ndim != 3 or feats.shape[-1] != self.in_dim:
            raise ValueError(
                f"feats must have shape (B, N, {self.in_dim}), got {tuple(feats.shape)}"
                + (" (image features + log focal, focal_input=True)" if self.focal_input else "")
            )
        B, N, _ = feats.shape
        if N < 1:
            raise ValueError("feats has no frames (N = 0)")
        log_focal = feats[..., self.feat_dim:]
        feats = feats[..., :self.feat_dim]
        if self.standardize:  # on the flat vector, before any reshape
            feats = (feats - self.feat_mean.to(feats)) / self.feat_std.to(feats)
        if self.feat_drop is not None:  # after the standardisation, the focal channels untouched
            feats = self.feat_drop(feats)
        if self.tokens == "patch":
            tok = embed_patches(self, self.patches.cells(feats))
        else:
            z = relative_features(feats) if self.relative else self.feat_norm(feats)
            x = torch.cat([z, reference_indicator(B, N, feats)], dim=-1)
            tok = self.feat_proj(x)
            if self.tokens == "context":
                tok = tok + self.context(feats)
            if self.correlation is not None:
                tok = tok + self.correlation(feats)
        if self.focal_embed is not None:
            emb = self.focal_embed(log_focal.to(self.focal_embed[0].weight.dtype))
            tok = tok + (emb[:, :, None] if self.tokens == "patch" else emb)
        return tok

    def _patch_forward(self, tok: torch.Tensor, cam: torch.Tensor) -> torch.Tensor:
        """Patch tokens ``(B, N, P, d)`` and camera tokens ``(B, N, d)`` -> final camera tokens
        ``(B, N, d)`` after the alternating frame-wise / global layers."""
        dt = torch.promote_types(tok.dtype, cam.dtype)
        x = torch.cat([cam[:, :, None].to(dt), tok.to(dt)], dim=2)  # camera token first
        return self.final_norm(alternating_attention(self.blocks, x)[:, :, 0])

    def forward_tokens(
        self,
        tok: torch.Tensor,
        pose: torch.Tensor | None = None,
        t: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Image tokens ``(B, N, d_model)`` (patch mode: ``(B, N, P, d_model)``) from
        :meth:`frame_tokens` (+ pose and time) -> ``{name: (B, N, out)}``."""
        d = self.feat_proj.out_features
        if self.tokens == "patch":
            if tok.ndim != 4 or tok.shape[2:] != (self.num_patches, d):
                raise ValueError(f"tok must have shape (B, N, {self.num_patches}, {d}), got "
                                 f"{tuple(tok.shape)}")
        elif tok.ndim != 3 or tok.shape[-1] != d:
            raise ValueError(f"tok must have shape (B, N, {d}), got {tuple(tok.shape)}")
        B, N = tok.shape[:2]
        wdt = self.feat_proj.weight.dtype  # inputs in the weights' dtype; autocast lowers matmuls
        if self.tokens == "patch":  # pose and time go to the camera token of every frame
            cond = (self.camera_embed + reference_flag(N, self.ref_embed) * self.ref_embed)
            cond = cond.expand(B, N, d)
        else:
            cond = tok
        if self.pose_embed is not None:
            if pose is None or pose.shape != (B, N, self.pose_dim):
                got = None if pose is None else tuple(pose.shape)
                raise ValueError(f"pose must have shape ({B}, {N}, {self.pose_dim}), got {got}")
            cond = cond + self.pose_embed(pose.to(wdt))
        if self.time_embed is not None:
            if t is None or t.shape != (B,):
                got = None if t is None else tuple(t.shape)
                raise ValueError(f"t must have shape ({B},), got {got}")
            # the sinusoids see t at full precision (a bf16 t is off by up to 2e-3, i.e. by up
            # to 2 rad at the highest frequency); autocast lowers only the matrix products
            cond = cond + self.time_embed(t.to(full_precision_dtype(wdt)))[:, None, :]
        h = self._patch_forward(tok, cond) if self.tokens == "patch" else self.encoder(cond)
        # outputs leave the network at (at least) float32, whatever autocast ran inside
        return {name: _full(head(h)) for name, head in self.heads.items()}

    def forward(
        self,
        feats: torch.Tensor,
        pose: torch.Tensor | None = None,
        t: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """``feats (B, N, in_dim)``, ``pose (B, N, P)``, ``t (B,)`` -> ``{name: (B, N, out)}``.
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
