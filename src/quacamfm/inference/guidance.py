"""Geometric guidance of the QuacamFM flow: epipolar (Sampson) corrections of its velocities.

The paper leaves geometric guidance to future work; this module adds it at inference time only
(the trained model is unchanged), as a **wrapper around the velocity field** that the model's
own sampler integrates (:meth:`quacamfm.models.pose_flow.PoseFlowModel.sample`,
``velocity_wrapper=``), not as a second sampler. Conventions: XYZW unit quaternions, OpenCV
``cam_from_world`` poses, pixel centres at ``(col + 0.5, row + 0.5)``.

1. **Correspondences** (a :class:`~quacamfm.geometry.epipolar.MatchSet` in pixels of the
   crops the model sees, whose intrinsics the item gives), once per sample: from the matcher
   interface of :mod:`quacamfm.matching` (``matcher=``, XFeat + LighterGlue by default, run on
   the full-resolution photos when the item names them) or from OpenCV SIFT on the crops
   (:mod:`quacamfm.inference.guidance_matches`).
2. **Epipolar error** (:func:`robust_sampson_loss`): the Sampson error of every match
   (:func:`quacamfm.geometry.epipolar.sampson_errors`) made robust with a Cauchy (default) or
   Huber function of scale ``scale_px``, averaged per pair, then over pairs (one number per
   hypothesis).
3. **Guided field** (:class:`EpipolarGuidance`): during the last ``last_steps`` steps the
   network's body-frame angular velocity ``omega`` and translation velocity ``taudot`` are
   corrected by ``iters`` gradient steps (torch autograd) on the robust error of the endpoint
   they imply (:meth:`quacamfm.flow.manifolds.RotationManifold.endpoint` on the sphere,
   ``tau1_hat = tau_t + (1 - t) taudot``). Each gradient step is a backtracking line search run
   per hypothesis: the first trial moves the endpoint by at most ``strength * max_step_deg``
   degrees on any camera, then halves, and a trial is accepted only if it lowers that
   hypothesis' error (so the error never rises). The solver then advances the state with the
   corrected ``omega`` by its ``q (x) Exp(omega dt)`` step, so it stays on the unit sphere.

With no usable pair at all, the field is the unguided one (with a warning).
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from quacamfm.flow import SPHERE
from quacamfm.flow.solvers import VelocityFn
from quacamfm.geometry.epipolar import MatchSet, sampson_errors
from quacamfm.geometry.quaternion import quat_to_rotmat
from quacamfm.matching.opencv_sift import SiftConfig

from .guidance_matches import check_guidance_matcher

__all__ = [
    "GuidanceConfig",
    "robust_sampson_loss",
    "correct_velocity",
    "EpipolarGuidance",
    "parse_guidance_options",
]


@dataclass
class GuidanceConfig:
    """Settings of the geometric guidance (see the module docstring)."""

    last_steps: int = 10  # guided steps at the end of the flow (e.g. last 10 of 30)
    strength: float = 1.0  # multiplies the largest trial move (0 disables the correction)
    iters: int = 2  # gradient steps per guided flow step
    max_step_deg: float = 2.0  # largest endpoint rotation move per gradient step, degrees
    line_search: int = 6  # halvings tried per gradient step
    loss: str = "cauchy"  # "cauchy" or "huber"
    scale_px: float = 2.0  # robust scale of the epipolar distance, pixels
    #: None: xfeat (quacamfm-sfm's default) when the matching extra is installed, else
    #: opencv-sift (with a warning); or a name of guidance_matches.guidance_matcher_names()
    matcher: str | None = None
    originals: bool = True  # a matcher of quacamfm.matching runs on the full-resolution photos
    ratio: float = 0.8  # Lowe's ratio test (opencv-sift)
    min_matches: int = 12  # a pair needs this many matches to contribute
    max_matches: int = 256  # per pair, the best (by ratio, or the matcher's score) are kept
    ransac: bool = True  # filter matches with a RANSAC fundamental matrix (crop pixels)
    ransac_px: float = 2.0
    max_features: int = 1000  # SIFT key points per image (opencv-sift)

    def __post_init__(self) -> None:
        if int(self.last_steps) != self.last_steps or self.last_steps < 0:
            raise ValueError(f"GuidanceConfig.last_steps must be an integer >= 0, got "
                             f"{self.last_steps!r}")
        if int(self.iters) != self.iters or self.iters < 0:
            raise ValueError(f"GuidanceConfig.iters must be an integer >= 0, got {self.iters!r}")
        if not self.strength >= 0:
            raise ValueError(f"GuidanceConfig.strength must be >= 0, got {self.strength!r}")
        if self.loss not in ("cauchy", "huber"):
            raise ValueError(f"GuidanceConfig.loss must be 'cauchy' or 'huber', got {self.loss!r}")
        for name in ("scale_px", "max_step_deg", "ransac_px"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GuidanceConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.ratio <= 1:
            raise ValueError(f"GuidanceConfig.ratio must be in (0, 1], got {self.ratio!r}")
        for name in ("min_matches", "max_matches", "max_features", "line_search"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"GuidanceConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        self.min_matches = max(int(self.min_matches), 8 if self.ransac else 1)
        if self.matcher is not None:
            self.matcher = check_guidance_matcher(self.matcher)

    def sift(self) -> SiftConfig:
        """The matching part of the settings."""
        return SiftConfig(ratio=self.ratio, min_matches=self.min_matches,
                          max_matches=self.max_matches, ransac=self.ransac,
                          ransac_px=self.ransac_px, max_features=self.max_features)


def robust_sampson_loss(R: torch.Tensor, t: torch.Tensor, K: torch.Tensor, matches: MatchSet,
                        loss: str = "cauchy", scale_px: float = 2.0) -> torch.Tensor:
    """``(B,)`` mean over pairs of the per-pair mean robust Sampson error (see the module
    docstring). Cauchy: ``c^2/2 log(1 + e/c^2)``; Huber on ``d = sqrt(e)``: ``d^2/2`` below ``c``,
    ``c (d - c/2)`` above. Zero when there are no pairs."""
    e = sampson_errors(R, t, K, matches)
    if matches.num_pairs == 0:
        return R.new_zeros(R.shape[0])
    c2 = float(scale_px) ** 2
    if loss == "cauchy":
        rho = 0.5 * c2 * torch.log1p(e / c2)
    elif loss == "huber":
        d = torch.sqrt(e + 1e-12)
        c = float(scale_px)
        rho = torch.where(d <= c, 0.5 * e, c * (d - 0.5 * c))
    else:
        raise ValueError(f"loss must be 'cauchy' or 'huber', got {loss!r}")
    m = matches.mask.to(rho.dtype)
    per_pair = (rho * m).sum(-1) / m.sum(-1).clamp_min(1.0)
    return per_pair.mean(-1)


def correct_velocity(q: torch.Tensor, tau: torch.Tensor, omega: torch.Tensor,
                     taudot: torch.Tensor, t: float, K: torch.Tensor, matches: MatchSet,
                     cfg: GuidanceConfig) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
    """Correct ``omega (B, N, 3)`` and ``taudot (B, N, 3)`` at state ``q (B, N, 4)`` XYZW,
    ``tau (B, N, 3)``, time ``t`` by ``cfg.iters`` line-searched gradient steps on the robust
    Sampson error of the implied endpoint (module docstring). Returns the corrected velocities
    and ``{"loss_before", "loss_after"}`` (means over B)."""
    rem = max(1.0 - float(t), 1e-3)
    dt64 = torch.float64
    q64, tau64 = q.detach().to(dt64), tau.detach().to(dt64)
    om = omega.detach().to(dt64).clone()
    td = taudot.detach().to(dt64).clone()

    def loss_of(o: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        R1 = quat_to_rotmat(SPHERE.endpoint(q64, o, rem))
        t1 = tau64 + rem * v
        return robust_sampson_loss(R1, t1, K, matches, cfg.loss, cfg.scale_px)

    with torch.no_grad():
        cur = loss_of(om, td)
    before = float(cur.mean())
    max_move = np.deg2rad(cfg.max_step_deg) * cfg.strength
    for _ in range(cfg.iters if cfg.strength > 0 else 0):
        with torch.enable_grad():
            o = om.clone().requires_grad_(True)
            v = td.clone().requires_grad_(True)
            total = loss_of(o, v).sum()
            g_o, g_v = torch.autograd.grad(total, (o, v))
        # first trial: the largest per-camera endpoint rotation move equals max_move
        gmax = (rem * g_o.norm(dim=-1)).amax(-1).clamp_min(1e-12)  # (B,)
        alpha = (max_move / gmax)[:, None, None]
        best_o, best_v, best = om, td, cur
        with torch.no_grad():
            for _ls in range(cfg.line_search):
                o_try, v_try = om - alpha * g_o, td - alpha * g_v
                l_try = loss_of(o_try, v_try)
                better = (l_try < best) & torch.isfinite(l_try)
                upd = better & (best == cur)  # keep the first (largest) improving trial
                if upd.any():
                    best_o = torch.where(upd[:, None, None], o_try, best_o)
                    best_v = torch.where(upd[:, None, None], v_try, best_v)
                    best = torch.where(upd, l_try, best)
                alpha = alpha * 0.5
        if torch.equal(best, cur):
            break
        om, td, cur = best_o, best_v, best
    stats = {"loss_before": before, "loss_after": float(cur.mean())}
    return om.to(omega.dtype), td.to(taudot.dtype), stats


class EpipolarGuidance:
    """Velocity-field wrapper (``velocity_wrapper`` of ``PoseFlowModel.sample``): the field of
    the last ``cfg.last_steps`` of ``steps`` steps corrected by :func:`correct_velocity`.

    Args:
        K: ``(N, 3, 3)`` intrinsics of the N images the matches are in.
        matches: the sample's correspondences (``num_frames == N``).
        cfg: guidance settings; steps: the number of solver steps (to find the last ones).

    After sampling, :attr:`info` holds ``{"guided", "num_pairs", "guided_evals",
    "loss_first", "loss_last"}``.
    """

    def __init__(self, K: torch.Tensor, matches: MatchSet, cfg: GuidanceConfig | None = None,
                 steps: int = 30) -> None:
        self.K = K
        self.matches = matches
        self.cfg = cfg or GuidanceConfig()
        self.steps = int(steps)
        self.info: dict[str, Any] = {"guided": False, "num_pairs": matches.num_pairs,
                                     "guided_evals": 0, "loss_first": None, "loss_last": None}

    @property
    def active(self) -> bool:
        c = self.cfg
        return self.matches.num_pairs > 0 and c.last_steps > 0 and c.iters > 0 \
            and c.strength > 0

    def __call__(self, velocity_fn: VelocityFn) -> VelocityFn:
        if not self.active:
            if self.matches.num_pairs == 0:
                warnings.warn("geometric guidance: no image pair has enough matches; sampling "
                              "without guidance", RuntimeWarning, stacklevel=2)
            return velocity_fn
        t_start = (self.steps - min(int(self.cfg.last_steps), self.steps)) / self.steps - 1e-9
        info = self.info

        def field(q: torch.Tensor, tau: torch.Tensor, t: float):
            if q.shape[-2] != self.matches.num_frames:
                raise ValueError(f"matches are for {self.matches.num_frames} frames, the state "
                                 f"has {q.shape[-2]}")
            omega, taudot = velocity_fn(q, tau, t)
            if t < t_start:
                return omega, taudot
            omega, taudot, st = correct_velocity(q, tau, omega, taudot, t, self.K,
                                                 self.matches, self.cfg)
            info["guided"] = True
            info["guided_evals"] += 1
            if info["loss_first"] is None:
                info["loss_first"] = st["loss_before"]
            info["loss_last"] = st["loss_after"]
            return omega, taudot

        return field


def parse_guidance_options(arg: str) -> tuple[str, dict[str, Any]]:
    """``"CHECKPOINT[,key=value]..."`` -> ``(CHECKPOINT, {GuidanceConfig field: value})``
    (``last`` is short for ``last_steps``); ``ValueError`` naming a bad option."""
    head, *opts = arg.split(",")
    fields = {f.name: f.type for f in dataclasses.fields(GuidanceConfig)}
    alias = {"last": "last_steps"}
    out: dict[str, Any] = {}
    for o in opts:
        key, sep, val = o.partition("=")
        key = alias.get(key.strip(), key.strip())
        if not sep or key not in fields:
            raise ValueError(f"bad guidance option {o!r} in {arg!r}; use key=value with key in "
                             f"{sorted(fields)} (or 'last')")
        typ = fields[key]
        if typ == "bool":
            word = val.strip().lower()
            if word not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError(f"guidance option {key} needs true or false, got {val!r}")
            out[key] = word in ("1", "true", "yes")
        elif typ in ("str", "str | None"):
            out[key] = val.strip()
            if key == "matcher":
                out[key] = check_guidance_matcher(out[key])
        else:
            try:
                out[key] = int(val) if typ == "int" else float(val)
            except ValueError:
                raise ValueError(f"guidance option {key} needs a {typ}, got {val!r}") from None
    return head, out
