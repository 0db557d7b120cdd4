"""Diffusion: a PoseDiffusion-style DDPM on QuacamFM's backbone and trunk (no geometric guidance).

State per camera: the 7-vector ``x = (t_cam_from_world (3), q (4) XYZW)`` in the canonical frame
(targets' quaternions with ``w >= 0``). The same
:class:`~quacamfm.models.velocity.FrameTokenTransformer` as QuacamFM (equal capacity) gets the
noisy pose vector as its pose input and the timestep through its time embedding (``n / T`` in
[0, 1)), and predicts the noise ``epsilon (7)``.

* Schedule: ``T = 100`` steps, **linear** ``beta_n`` from ``1e-4`` to ``0.1``,
  ``alpha_bar_n = prod_{m <= n} (1 - beta_m)`` (:func:`linear_beta_schedule`).
* Forward process: ``x_n = sqrt(alpha_bar_n) x_0 + sqrt(1 - alpha_bar_n) eps``
  (:meth:`DiffusionModel.q_sample`); loss ``mean (eps_hat - eps)^2`` on batches repeated
  ``cfg.time_repeats`` times at fresh ``n ~ U{0..T-1}`` (features reused, as in QuacamFM).
* Sampling: ancestral DDPM from ``x_{T} ~ N(0, I)`` with the caller's generator:
  ``x_{n-1} = (x_n - beta_n / sqrt(1 - alpha_bar_n) eps_hat) / sqrt(1 - beta_n) + sigma_n z``
  with the posterior variance ``sigma_n^2 = beta_n (1 - alpha_bar_{n-1}) / (1 - alpha_bar_n)``
  (no noise at the last step). At the end the quaternion is normalised (sign: ``w >= 0``) and
  the poses are re-canonicalised so that frame 0 is exactly the identity, like QuacamFM.

The number of denoising steps is fixed (T): ``sample(steps=..., solver=...)`` ignores both (they
exist for the common interface; the eval predictor reports ``steps = T``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from quacamfm.configs.model import ModelConfig
from quacamfm.geometry.quaternion import quat_canonical_sign, rotmat_to_quat

from .base import SampleOutput, geometry_precision, recanonicalize
from .trunk import TrunkPoseModel
from .velocity import FrameTokenTransformer, full_precision_dtype, repeat_tokens

__all__ = ["linear_beta_schedule", "DiffusionModel"]

NUM_STEPS = 100
BETA_START = 1e-4
BETA_END = 0.1


def linear_beta_schedule(num_steps: int = NUM_STEPS, beta_start: float = BETA_START,
                         beta_end: float = BETA_END) -> tuple[torch.Tensor, torch.Tensor]:
    """``(betas (T,), alpha_bars (T,))`` float64 of the linear schedule (index n = 0..T-1)."""
    if int(num_steps) != num_steps or num_steps < 1:
        raise ValueError(f"num_steps must be a positive integer, got {num_steps!r}")
    if not 0 < beta_start <= beta_end < 1:
        raise ValueError(f"need 0 < beta_start <= beta_end < 1, got {beta_start}, {beta_end}")
    betas = torch.linspace(beta_start, beta_end, int(num_steps), dtype=torch.float64)
    return betas, torch.cumprod(1.0 - betas, dim=0)


class DiffusionModel(TrunkPoseModel):
    """DDPM pose model (see the module docstring); interface of
    :class:`~quacamfm.models.pose_flow.PoseFlowModel`."""

    pose_vector_dim = 7

    def __init__(self, cfg: ModelConfig, build_backbone: bool = True,
                 feat_dim: int | None = None) -> None:
        super().__init__(cfg, build_backbone, feat_dim)
        self.num_steps = NUM_STEPS
        betas, abar = linear_beta_schedule(NUM_STEPS, BETA_START, BETA_END)
        self.register_buffer("betas", betas.float(), persistent=False)
        self.register_buffer("alpha_bars", abar.float(), persistent=False)
        d = self.pose_vector_dim
        self.net = FrameTokenTransformer(self.feat_dim, d, {"eps": d}, cfg, use_time=True)

    # ------------------------------------------------------------------ pieces
    @staticmethod
    def poses_to_state(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``R (..., 3, 3)``, ``t (..., 3)`` -> ``x (..., 7) = (t, q XYZW with w >= 0)``."""
        return torch.cat([t, rotmat_to_quat(R, check=False)], dim=-1)

    def q_sample(self, x0: torch.Tensor, n: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
        """Forward process ``sqrt(abar_n) x0 + sqrt(1 - abar_n) eps``; ``x0, eps (B, N, 7)``,
        ``n (B,)`` long step indices in ``[0, T)``."""
        ab = self.alpha_bars.to(x0)[n][:, None, None]
        return ab.sqrt() * x0 + (1.0 - ab).sqrt() * eps

    def denoise(self, tok: torch.Tensor, x: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
        """Predicted noise ``(B, N, 7)`` at the noisy pose vector ``x (B, N, 7)`` and steps
        ``n (B,)``, from the image tokens ``tok = net.frame_tokens(feats)`` ``(B, N, d_model)``,
        or ``(B, N, P, d_model)`` with patch tokens (computed once per sample and reused over the
        time repeats, the T steps and the hypotheses)."""
        t = n.to(x.dtype) / self.num_steps
        return self.net.forward_tokens(tok, x, t)["eps"].to(x.dtype)

    def trunk_inputs(self, feats: torch.Tensor) -> torch.Tensor:
        """The image tokens of ``feats``: the per-sample input of :meth:`denoise`."""
        return self.net.frame_tokens(feats)

    def trunk_pass(self, tok: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """One denoiser evaluation on a random pose vector (what ``bench`` times per step), from
        :meth:`trunk_inputs`."""
        x = torch.randn(*tok.shape[:2], self.pose_vector_dim, generator=generator,
                        device=generator.device).to(tok)
        n = torch.full((tok.shape[0],), self.num_steps // 2, device=tok.device)
        return self.denoise(tok, x, n)

    # ------------------------------------------------------------------ training
    def compute_loss(self, batch: dict,
                     generator: torch.Generator) -> tuple[torch.Tensor, dict[str, float]]:
        """Noise-prediction MSE. Returns ``(loss, {"eps"})``; draws ``n`` and ``eps`` from
        ``generator``."""
        if not isinstance(generator, torch.Generator):
            raise TypeError("compute_loss needs a torch.Generator (seeded by the caller)")
        feats = self.batch_features(batch)
        R1, t1 = self.targets(batch, feats)
        r = self.cfg.time_repeats
        B, N = feats.shape[:2]
        x0 = self.poses_to_state(R1, t1).repeat(r, 1, 1)
        tok_r = repeat_tokens(self.trunk_inputs(feats), r)  # image tokens computed once
        gdev = generator.device
        n = torch.randint(0, self.num_steps, (r * B,), generator=generator, device=gdev)
        eps = torch.randn(r * B, N, self.pose_vector_dim, generator=generator, device=gdev,
                          dtype=x0.dtype)
        n, eps = n.to(feats.device), eps.to(feats.device)
        x_n = self.q_sample(x0, n, eps)
        eps_hat = self.denoise(tok_r, x_n, n)
        with geometry_precision(feats.device):
            loss = F.mse_loss(eps_hat, eps)
        v = float(loss.detach())
        if not torch.isfinite(torch.tensor(v)):
            raise FloatingPointError(f"loss part 'eps' is not finite ({v})")
        return loss, {"eps": v}

    # ------------------------------------------------------------------ sampling
    @torch.no_grad()
    def sample(self, feats: torch.Tensor, num_hypotheses: int, generator: torch.Generator,
               steps: int | None = None, solver: str = "ddpm",
               record: bool = False) -> SampleOutput:
        """Ancestral DDPM sampling of K hypotheses per sample (run as one batch of ``B * K``).
        ``steps`` and ``solver`` are ignored (always the T DDPM steps); ``record`` keeps the
        normalised states of all ``T + 1`` steps. Returns :class:`SampleOutput` ``(B, K, N, .)``."""
        if not isinstance(generator, torch.Generator):
            raise TypeError("sample needs a torch.Generator (seeded by the caller)")
        K = self.check_feats(feats, num_hypotheses)
        B, N = feats.shape[:2]
        tok = self.trunk_inputs(feats).repeat_interleave(K, dim=0)  # once for all T steps
        gdev = generator.device
        x = torch.randn(B * K, N, self.pose_vector_dim, generator=generator, device=gdev,
                        dtype=full_precision_dtype(feats.dtype)).to(feats.device)
        betas = self.betas.to(x)
        abar = self.alpha_bars.to(x)
        traj = [x] if record else None
        for n in range(self.num_steps - 1, -1, -1):
            nn_ = torch.full((B * K,), n, device=feats.device, dtype=torch.long)
            eps = self.denoise(tok, x, nn_)
            mean = (x - betas[n] / (1.0 - abar[n]).sqrt() * eps) / (1.0 - betas[n]).sqrt()
            if n > 0:
                var = betas[n] * (1.0 - abar[n - 1]) / (1.0 - abar[n])
                z = torch.randn(x.shape, generator=generator, device=gdev, dtype=x.dtype)
                x = mean + var.sqrt() * z.to(x.device)
            else:
                x = mean
            if record:
                traj.append(x)

        def to_poses(s: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            q = s[..., 3:]
            q, tau = recanonicalize(q / q.norm(dim=-1, keepdim=True).clamp_min(1e-8), s[..., :3])
            return quat_canonical_sign(q), tau

        q, tau = to_poses(x)
        q, tau = q.reshape(B, K, N, 4), tau.reshape(B, K, N, 3)
        if record:
            qt, tt = to_poses(torch.stack(traj))
            return SampleOutput.from_state(q, tau, qt.reshape(-1, B, K, N, 4),
                                          tt.reshape(-1, B, K, N, 3))
        return SampleOutput.from_state(q, tau)
