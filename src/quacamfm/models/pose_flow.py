"""QuacamFM: a conditional flow-matching model of the N camera poses of a sample.

Rotations are unit quaternions in **XYZW** order; poses are ``cam_from_world`` in OpenCV axes,
expressed in the canonical frame (frame 0 = reference = identity, translations median-scaled).

The velocity field is a :class:`~quacamfm.models.velocity.FrameTokenTransformer` conditioned on
per-frame image features, the current pose ``(q_t, tau_t)`` and t:

* ``rotation_path="slerp"`` (QuacamFM): outputs a body-frame angular velocity ``omega (3)``;
  the pose input is the flattened rotation matrix of ``q_t`` (9) and ``tau_t`` (3), so the
  prediction does not depend on the sign of ``q_t`` (``q`` and ``-q`` are the same rotation and
  the slerp target is sign invariant).
* ``rotation_path="lerp"`` (QuacamFM-lerp): outputs a 4-d quaternion velocity; the target
  ``q1 - q0`` changes sign with the state, so the pose input additionally carries the signed,
  normalised quaternion ``q_t / |q_t|`` (4 + 9 + 3 = 16 inputs).

Loss (:meth:`PoseFlowModel.compute_loss`, the paper's Eq. loss):
``w_omega L_omega + w_taudot L_taudot + w_rot L_rot + w_trans L_trans`` with

* ``L_omega = mean |v_rot - v*|`` (v* = ``Log(q0^-1 q1)`` for slerp, ``q1 - q0`` for lerp),
* ``L_taudot = mean |v_trans - (tau1 - tau0)|``,
* ``L_rot = mean |R(q1_hat) - R1|`` (L1 between rotation matrices: sign invariant and with a
  non-vanishing gradient at the optimum), on the endpoint reconstructed from the current state,
  ``q1_hat = q_t (x) Exp((1 - t) omega)`` (slerp) or ``normalize(q_t + (1 - t) v)`` (lerp),
* ``L_trans = mean |tau1_hat - tau1|`` with ``tau1_hat = tau_t + (1 - t) v_trans``.

All means run over every element of the ``(time_repeats * B, N, .)`` tensors, frame 0 included.

Sampling integrates the learnt field from the prior with :func:`quacamfm.flow.integrate`; frame
0 is *not* pinned during the flow. After integration the poses are **re-canonicalised** so that
frame 0 is exactly the identity: ``q_i <- q_i (x) q_0^-1``, ``t_i <- t_i - R_i' t_0`` (the
relative poses are unchanged). The translation scale is whatever the model produces (trained on
median-normalised targets); no rescaling is applied.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F

from quacamfm.configs.model import ModelConfig
from quacamfm.flow import SPHERE, PosePrior, TranslationLerpPath, build_rotation_path, integrate
from quacamfm.flow.solvers import DEFAULT_SOLVER, VelocityFn
from quacamfm.geometry.quaternion import check_rotmat, quat_to_rotmat, rotmat_to_quat

from .base import PoseModel, SampleOutput, geometry_precision, recanonicalize
from .velocity import FrameTokenTransformer, full_precision_dtype, repeat_tokens

__all__ = ["PoseFlowModel"]


class PoseFlowModel(PoseModel):
    """QuacamFM / QuacamFM-lerp velocity model (see the module docstring); the arguments are
    :class:`~quacamfm.models.base.PoseModel`'s."""

    has_prior_scale = True

    def __init__(
        self, cfg: ModelConfig, build_backbone: bool = True, feat_dim: int | None = None
    ) -> None:
        super().__init__(cfg, build_backbone, feat_dim)
        self.path = build_rotation_path(cfg.rotation_path)
        self.trans_path = TranslationLerpPath()
        self.prior = PosePrior(cfg.prior_rot_std, cfg.prior_trans_std)
        self.pose_dim = 12 if self.path.manifold is SPHERE else 16
        self.net = FrameTokenTransformer(
            self.feat_dim,
            self.pose_dim,
            {"rot": self.path.velocity_dim, "trans": 3},
            cfg,
            use_time=True,
        )

    # ------------------------------------------------------------------ velocity

    def pose_input(self, q_t: torch.Tensor, tau_t: torch.Tensor) -> torch.Tensor:
        """``(B, N, P)`` pose input: slerp ``[vec(R(q_t)), tau_t]`` (sign invariant, P = 12);
        lerp ``[q_t/|q_t|, vec(R), tau_t]`` (P = 16)."""
        qn = q_t / q_t.norm(dim=-1, keepdim=True).clamp_min(1e-8)
        R = quat_to_rotmat(qn).flatten(-2)
        if self.path.manifold is SPHERE:
            return torch.cat([R, tau_t], dim=-1)
        return torch.cat([qn, R, tau_t], dim=-1)

    def velocity(
        self,
        feats: torch.Tensor,
        q_t: torch.Tensor,
        tau_t: torch.Tensor,
        t: torch.Tensor | float,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicted velocities at state ``q_t (B, N, 4)`` XYZW, ``tau_t (B, N, 3)``, time ``t``
        (``(B,)`` or a float), for image features ``feats (B, N, D_feat)``. Returns ``v_rot
        (B, N, 3)`` angular velocity (slerp) or ``(B, N, 4)`` quaternion velocity (lerp), and
        ``v_trans (B, N, 3)``. Equal to ``velocity_from_tokens(net.frame_tokens(feats), ...)``."""
        return self.velocity_from_tokens(self.net.frame_tokens(feats), q_t, tau_t, t)

    def velocity_from_tokens(
        self,
        tok: torch.Tensor,
        q_t: torch.Tensor,
        tau_t: torch.Tensor,
        t: torch.Tensor | float,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`velocity` from precomputed image tokens ``tok = net.frame_tokens(feats)``
        ``(B, N, d_model)``, or ``(B, N, P, d_model)`` with patch tokens (reused over time
        repeats, flow steps and hypotheses)."""
        B, N = tok.shape[:2]
        if q_t.shape != (B, N, 4) or tau_t.shape != (B, N, 3):
            raise ValueError(
                f"q_t must be ({B}, {N}, 4) and tau_t ({B}, {N}, 3), got {tuple(q_t.shape)} "
                f"and {tuple(tau_t.shape)}"
            )
        t = torch.as_tensor(t, dtype=full_precision_dtype(q_t.dtype), device=tok.device)
        if t.ndim == 0:
            t = t.expand(B)
        with geometry_precision(tok.device):
            pose = self.pose_input(q_t, tau_t)
        out = self.net.forward_tokens(tok, pose, t)
        return out["rot"].to(q_t.dtype), out["trans"].to(tau_t.dtype)

    # ------------------------------------------------------------------ training

    def compute_loss(
        self, batch: dict, generator: torch.Generator
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """Flow-matching loss of a collated batch.

        ``batch``: ``"features" (B, N, D_feat)`` or ``"images" (B, N, 3, S, S)``, and targets
        ``"R_cam_from_world" (B, N, 3, 3)``, ``"t_cam_from_world" (B, N, 3)`` (canonical frame).
        The batch is repeated ``cfg.time_repeats`` times (features computed once), each copy with
        its own prior draw and ``t ~ U(0, 1)`` per sample, all from ``generator``.

        Returns ``(loss, parts)``, ``parts = {"omega", "taudot", "rot", "trans"}`` (unweighted
        floats). Raises ``FloatingPointError`` naming the part that is not finite.
        """
        if not isinstance(generator, torch.Generator):
            raise TypeError("compute_loss needs a torch.Generator (seeded by the caller)")
        for key in ("R_cam_from_world", "t_cam_from_world"):
            if key not in batch:
                raise ValueError(f"batch is missing the target '{key}'")
        feats = self.batch_features(batch)  # backbone and network: under the caller's autocast
        B, N = feats.shape[:2]
        dev = feats.device
        dt = full_precision_dtype(feats.dtype)  # poses, paths and losses: >= float32
        r = self.cfg.time_repeats
        tok_r = repeat_tokens(self.net.frame_tokens(feats), r)  # image tokens computed once
        with geometry_precision(dev):
            R1 = batch["R_cam_from_world"].to(device=dev, dtype=dt)
            tau1 = batch["t_cam_from_world"].to(device=dev, dtype=dt)
            if R1.shape != (B, N, 3, 3) or tau1.shape != (B, N, 3):
                raise ValueError(
                    f"targets must be R_cam_from_world ({B}, {N}, 3, 3) and t_cam_from_world "
                    f"({B}, {N}, 3), got {tuple(R1.shape)} and {tuple(tau1.shape)}"
                )
            check_rotmat(R1, "batch['R_cam_from_world']")
            R1 = R1.repeat(r, 1, 1, 1)
            tau1 = tau1.repeat(r, 1, 1)
            q1 = rotmat_to_quat(R1, check=False)
            gdev = generator.device
            q0, tau0 = self.prior.sample((r * B, N), generator, dtype=dt, device=gdev)
            t = torch.rand(r * B, generator=generator, dtype=dt, device=gdev)
            q0, tau0, t = q0.to(dev), tau0.to(dev), t.to(dev)
            rot = self.path.sample(q0, q1, t[:, None])
            trans = self.trans_path.sample(tau0, tau1, t[:, None])

        v_rot, v_trans = self.velocity_from_tokens(tok_r, rot.x_t, trans.x_t, t)

        with geometry_precision(dev):
            rem = (1.0 - t)[:, None, None]
            q1_hat = self.path.manifold.endpoint(rot.x_t, v_rot, rem)
            tau1_hat = trans.x_t + rem * v_trans

            losses = {
                "omega": F.l1_loss(v_rot, rot.velocity),
                "taudot": F.l1_loss(v_trans, trans.velocity),
                "rot": F.l1_loss(quat_to_rotmat(q1_hat), R1),
                "trans": F.l1_loss(tau1_hat, tau1),
            }
        cfg = self.cfg
        weights = {
            "omega": cfg.loss_w_omega,
            "taudot": cfg.loss_w_taudot,
            "rot": cfg.loss_w_rot,
            "trans": cfg.loss_w_trans,
        }
        parts = {k: float(v.detach()) for k, v in losses.items()}
        for k, v in parts.items():
            if not torch.isfinite(torch.tensor(v)):
                raise FloatingPointError(f"loss part '{k}' is not finite ({v})")
        total = sum(weights[k] * losses[k] for k in losses)
        return total, parts

    # ------------------------------------------------------------------ sampling

    @torch.no_grad()
    def sample(
        self,
        feats: torch.Tensor,
        num_hypotheses: int,
        generator: torch.Generator,
        steps: int = 30,
        solver: str = DEFAULT_SOLVER,
        record: bool = False,
        velocity_wrapper: Callable[[VelocityFn], VelocityFn] | None = None,
        prior_scale: float = 1.0,
    ) -> SampleOutput:
        """Draw ``K = num_hypotheses`` pose sets per sample from features ``(B, N, D_feat)``.

        The K hypotheses run as one batch of ``B * K`` (features repeated, computed once and
        reused at every step); the prior is drawn from ``generator``. ``solver`` is ``"euler"``
        (the paper's), ``"heun"`` or ``"midpoint"``. The result is re-canonicalised so frame 0 is
        exactly the identity (see the module docstring); shapes in :class:`SampleOutput`.

        ``velocity_wrapper`` turns the learnt field ``(q (B*K, N, 4), tau (B*K, N, 3), t) ->
        (v_rot, v_trans)`` into the field that is integrated (e.g. geometric guidance,
        :class:`quacamfm.inference.guidance.EpipolarGuidance`); ``None`` integrates the learnt
        field itself.

        ``prior_scale`` scales the prior's draws (:meth:`PosePrior.sample`): 1 is the paper's
        sampling; 0 starts every hypothesis at the identity and the origin, so the K hypotheses
        coincide.
        """
        if not isinstance(generator, torch.Generator):
            raise TypeError("sample needs a torch.Generator (seeded by the caller)")
        K = self.check_feats(feats, num_hypotheses)
        B, N = feats.shape[:2]
        # image tokens once for all steps and hypotheses: (B*K, N, [P,] d), row b*K + k
        tok = self.net.frame_tokens(feats).repeat_interleave(K, dim=0)
        q0, tau0 = self.prior.sample(  # the state stays >= float32 under autocast
            (B * K, N), generator, dtype=full_precision_dtype(feats.dtype),
            device=generator.device, scale=prior_scale
        )
        q0, tau0 = q0.to(feats.device), tau0.to(feats.device)

        def field(q: torch.Tensor, tau: torch.Tensor, t: float):
            return self.velocity_from_tokens(tok, q, tau, t)

        if velocity_wrapper is not None:
            field = velocity_wrapper(field)

        res = integrate(
            field, q0, tau0, steps=steps, method=solver, manifold=self.path.manifold, record=record
        )
        q, tau = recanonicalize(res.q, res.tau)
        q = q.reshape(B, K, N, 4)
        tau = tau.reshape(B, K, N, 3)
        q_traj = tau_traj = None
        if record:
            qt, tt = recanonicalize(res.q_traj, res.tau_traj)
            q_traj = qt.reshape(-1, B, K, N, 4)
            tau_traj = tt.reshape(-1, B, K, N, 3)
        return SampleOutput.from_state(q, tau, q_traj, tau_traj)
