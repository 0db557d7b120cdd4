"""Configuration of the pose models (QuacamFM and the baselines sharing its trunk).

:class:`ModelConfig` is a plain dataclass. Every field carries a one-line help string in
``dataclasses.field(metadata={"help": ...})`` (read it with :func:`field_help`; the training
CLI turns it into ``--help`` text). ``to_dict`` gives a JSON-friendly dict (tuples become lists)
and ``from_dict`` is strict: unknown keys raise ``ValueError`` naming them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ModelConfig", "field_help", "ROTATION_PATHS", "TOKEN_MODES"]

#: accepted values of ``ModelConfig.rotation_path``
ROTATION_PATHS = ("slerp", "lerp")

#: accepted values of ``ModelConfig.tokens``
TOKEN_MODES = ("frame", "patch", "context")

#: default of ``ModelConfig.context_layers`` (the only value accepted outside tokens='context')
_CONTEXT_LAYERS = 4


def _f(default: Any, help: str) -> Any:  # noqa: A002 - mirrors argparse's name
    return field(default=default, metadata={"help": help})


@dataclass
class ModelConfig:
    """Hyper-parameters of a pose model. Defaults are small enough for CPU; the paper uses
    DINO ViT-S/16 at 224 px, 8 layers, 8 heads, FFN 1024."""

    # --- image backbone
    backbone: str = _f("efficientnet_lite0", "image backbone (key of models.backbones.BACKBONES)")
    backbone_weights: str | None = _f(
        None, "backbone weights: None = embedded/default, 'random', 'hub' or a file path"
    )
    backbone_frozen: bool = _f(True, "freeze the backbone (eval mode, no gradients)")
    backbone_layer: str | None = _f(
        None,
        "feature map taken from the backbone: None = its final map; efficientnet_lite0 also "
        "takes 'block0'..'block6' (output of timm's blocks[i]; mid-level maps keep more geometry)",
    )
    backbone_trainable_blocks: int = _f(
        0,
        "with backbone_frozen: train the last k blocks of the backbone up to backbone_layer "
        "(efficientnet_lite0: blocks[i] and below, the stem never; tiny_cnn: its conv layers); "
        "the blocks below stay frozen, without autograd; BatchNorm keeps its running statistics "
        "(eval mode); no feature cache (their features change); 0 = all frozen",
    )
    feature_grid: int = _f(2, "g x g pooled grid of the backbone map per image (1 = global)")
    feature_standardize: bool = _f(
        False,
        "standardise every feature dimension with its mean / std over the training frames "
        "(stored in the model; needs a frozen backbone: the statistics of its feature cache, "
        "also with backbone_trainable_blocks, where they are those of the initial backbone)",
    )
    feature_scales: tuple = _f(
        (1.0, 0.5, 1.0 / 3.0), "input scales whose pooled features are averaged"
    )
    image_size: int = _f(160, "side S of the square image crops (pixels)")
    # --- transformer trunk
    d_model: int = _f(256, "width of the frame tokens in the transformer")
    num_layers: int = _f(4, "number of transformer encoder layers (paper: 8)")
    num_heads: int = _f(8, "attention heads per layer (must divide d_model)")
    ffn_dim: int = _f(1024, "hidden size of the transformer feed-forward blocks")
    dropout: float = _f(0.0, "dropout inside the transformer")
    feature_dropout: float = _f(
        0.0,
        "training only: dropout on the (standardised) image feature of every frame before it is "
        "tokenised, each channel zeroed with this probability and the rest scaled by 1 / (1 - p), "
        "so the trunk cannot rest on a few appearance channels; the focal channels are never "
        "dropped; 0 = off",
    )
    tokens: str = _f(
        "frame",
        "trunk tokens: 'frame' = one token per frame (image feature + pose + time); 'patch' = "
        "the g x g grid cells of every frame as tokens plus one camera token per frame (pose + "
        "time), the num_layers layers alternating frame-wise and global attention (frame, "
        "global, frame, ...; needs feature_grid >= 2 and num_layers >= 2); 'context' = the frame "
        "trunk, its image token plus a patch-token context (the cells of all frames through "
        "context_layers alternating frame-wise / global layers, computed once per sample; needs "
        "feature_grid >= 2)",
    )
    patch_pool: int = _f(
        0,
        "with tokens='patch' or 'context': average-pool the g x g cells to k x k before "
        "tokenising (0 = all g*g cells; k must divide feature_grid, e.g. 2 -> 4 patch tokens per "
        "frame)",
    )
    context_layers: int = _f(
        _CONTEXT_LAYERS,
        "with tokens='context': layers of the patch-token context encoder, alternating "
        "frame-wise and global attention (>= 2; other token modes require the default 4)",
    )
    correlation: bool = _f(
        False,
        "with tokens='frame' or 'context': add to every frame token an embedding of the cosine "
        "correlations between its g x g cells and those of the reference frame and of the other "
        "frames (models/correlation.py; computed once per sample; needs feature_grid >= 2)",
    )
    feature_relative: bool = _f(
        False,
        "with tokens='frame' or 'context': the image part of a frame token sees what differs "
        "between the frames, not what they show: each frame's (standardised) feature minus the "
        "sample's mean feature over its frames, divided by the RMS of those differences over "
        "the whole sample (one scale per sample, in place of the per-frame LayerNorm, so how "
        "much each frame differs is kept); with tokens='context' the context encoder still "
        "sees the features themselves",
    )
    focal_input: bool = _f(
        False,
        "condition every frame token on its camera's focal length: an MLP of log(fx, fy) in "
        "isotropic NDC of the crop (f_px / (min(H, W) / 2)), added to the image part of the token "
        "(models/velocity.py). The focal lengths come from the item's intrinsics: the data's "
        "cameras where it has them, else the photo reader's focal guess",
    )
    # --- flow
    rotation_path: str = _f(
        "slerp", "rotation path: 'slerp' (QuacamFM, angular velocity) or 'lerp' (QuacamFM-lerp)"
    )
    method: str = _f("quacamfm", "model family: quacamfm (slerp or lerp), posereg or diffusion")
    prior_rot_std: float = _f(1.0, "std of the prior's axis-angle rotation theta0 (radians)")
    prior_trans_std: float = _f(1.0, "std of the prior's translation tau0")
    # --- loss
    loss_w_omega: float = _f(1.0, "weight of the rotation-velocity L1 loss")
    loss_w_taudot: float = _f(1.0, "weight of the translation-velocity L1 loss")
    loss_w_rot: float = _f(0.1, "weight of the reconstructed-endpoint rotation loss")
    loss_w_trans: float = _f(2.0, "weight of the reconstructed-endpoint translation L1 loss")
    time_repeats: int = _f(4, "times each batch is repeated at fresh random t (features reused)")

    def __post_init__(self) -> None:
        self.feature_scales = tuple(float(s) for s in self.feature_scales)
        if not self.feature_scales or any(s <= 0 for s in self.feature_scales):
            raise ValueError(f"feature_scales must be positive, got {self.feature_scales}")
        k = self.backbone_trainable_blocks
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(
                f"ModelConfig.backbone_trainable_blocks must be an integer >= 0, got {k!r}"
            )
        if k and not self.backbone_frozen:
            raise ValueError(
                f"ModelConfig.backbone_trainable_blocks={k} unfreezes the top of a frozen "
                "backbone; with backbone_frozen=False the whole backbone trains already (set "
                "backbone_trainable_blocks=0, or backbone_frozen=True)"
            )
        for name in ("feature_grid", "image_size", "d_model", "num_layers", "num_heads",
                     "ffn_dim", "time_repeats"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ValueError(f"ModelConfig.{name} must be a positive integer, got {val!r}")
        if self.d_model % self.num_heads:
            raise ValueError(
                f"ModelConfig.d_model ({self.d_model}) must be divisible by num_heads "
                f"({self.num_heads})"
            )
        for name in ("dropout", "feature_dropout"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"ModelConfig.{name} must be in [0, 1), got {getattr(self, name)}")
        self._check_tokens()
        if not isinstance(self.focal_input, bool):
            raise ValueError(
                f"ModelConfig.focal_input must be true or false, got {self.focal_input!r}"
            )
        if self.method == "quacamfm-lerp":  # one identity: the QuacamFM model, lerp path
            self.method, self.rotation_path = "quacamfm", "lerp"
        if self.rotation_path not in ROTATION_PATHS:
            raise ValueError(
                f"ModelConfig.rotation_path must be one of {ROTATION_PATHS}, got "
                f"{self.rotation_path!r}"
            )
        for name in ("prior_rot_std", "prior_trans_std"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ModelConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("loss_w_omega", "loss_w_taudot", "loss_w_rot", "loss_w_trans"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"ModelConfig.{name} must be >= 0, got {getattr(self, name)}")

    def _check_tokens(self) -> None:
        if self.tokens not in TOKEN_MODES:
            raise ValueError(
                f"ModelConfig.tokens must be one of {TOKEN_MODES}, got {self.tokens!r}"
            )
        k = self.patch_pool
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"ModelConfig.patch_pool must be an integer >= 0, got {k!r}")
        n_ctx = self.context_layers
        if isinstance(n_ctx, bool) or not isinstance(n_ctx, int):
            raise ValueError(f"ModelConfig.context_layers must be an integer, got {n_ctx!r}")
        if self.tokens in ("patch", "context"):
            if self.feature_grid < 2:
                raise ValueError(
                    f"ModelConfig.tokens={self.tokens!r} needs feature_grid >= 2 (the patch "
                    "tokens are the cells of the g x g feature grid), got "
                    f"feature_grid={self.feature_grid}"
                )
            if self.tokens == "patch" and self.num_layers < 2:
                raise ValueError(
                    "ModelConfig.tokens='patch' needs num_layers >= 2 (layer 0 attends within "
                    f"each frame, layer 1 across frames), got num_layers={self.num_layers}"
                )
            if k and self.feature_grid % k:
                raise ValueError(
                    f"ModelConfig.patch_pool ({k}) must divide feature_grid "
                    f"({self.feature_grid})"
                )
        elif k:
            raise ValueError(
                f"ModelConfig.patch_pool ({k}) applies only to tokens='patch' or 'context', got "
                f"tokens={self.tokens!r}"
            )
        if self.tokens == "context" and n_ctx < 2:
            raise ValueError(
                "ModelConfig.tokens='context' needs context_layers >= 2 (frame-wise, then global "
                f"attention), got context_layers={n_ctx}"
            )
        if not isinstance(self.correlation, bool):
            raise ValueError(
                f"ModelConfig.correlation must be true or false, got {self.correlation!r}"
            )
        if not isinstance(self.feature_relative, bool):
            raise ValueError(f"ModelConfig.feature_relative must be true or false, got "
                             f"{self.feature_relative!r}")
        if self.feature_relative and self.tokens == "patch":
            raise ValueError("ModelConfig.feature_relative=True needs tokens='frame' or "
                             "'context', got tokens='patch'")
        if self.correlation and (self.tokens == "patch" or self.feature_grid < 2):
            raise ValueError(
                "ModelConfig.correlation=True needs tokens='frame' or 'context' and "
                f"feature_grid >= 2 (it correlates the cells of the grid), got "
                f"tokens={self.tokens!r}, feature_grid={self.feature_grid}"
            )
        if self.tokens != "context" and n_ctx != _CONTEXT_LAYERS:
            raise ValueError(
                f"ModelConfig.context_layers ({n_ctx}) applies only to tokens='context', got "
                f"tokens={self.tokens!r}"
            )

    def backbone_kwargs(self) -> dict:
        """Keyword arguments of :func:`quacamfm.models.backbones.build_backbone` besides name,
        weights and frozen: the one place where a config becomes backbone options. They fix the
        features of the initial (frozen) backbone, i.e. those of its feature cache;
        ``backbone_trainable_blocks`` is passed on by the model itself
        (:class:`quacamfm.models.base.PoseModel`)."""
        kw = {"grid": self.feature_grid, "scales": self.feature_scales,
              "input_size": self.image_size}
        if self.backbone_layer is not None:
            kw["layer"] = self.backbone_layer
        return kw

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict of all fields (``feature_scales`` as a list)."""
        out = dataclasses.asdict(self)
        out["feature_scales"] = list(self.feature_scales)
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        """Inverse of :meth:`to_dict`. Unknown keys raise ``ValueError`` naming them; missing
        keys take their defaults."""
        if not isinstance(d, dict):
            raise ValueError(f"ModelConfig.from_dict needs a dict, got {type(d).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown ModelConfig keys: {unknown}")
        return cls(**d)


def field_help() -> dict[str, str]:
    """Field name -> its one-line help string (for argparse)."""
    return {f.name: f.metadata.get("help", "") for f in dataclasses.fields(ModelConfig)}
