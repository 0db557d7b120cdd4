"""Geometric guidance for QuacamFM: epipolar (Sampson) corrections of the flow's velocities.

The paper leaves geometric guidance to future work; this module adds it at inference time only
(the trained model is unchanged). Conventions: XYZW unit quaternions, OpenCV ``cam_from_world``
poses, pixel coordinates whose pixel centres sit at ``(col + 0.5, row + 0.5)`` (the dataset's
intrinsics convention; OpenCV key points are shifted by +0.5 to match).

1. **Correspondences** (:func:`sift_matches`), once per sample: OpenCV SIFT on the N model
   crops, Lowe's ratio test with mutual consistency, optionally a RANSAC fundamental-matrix
   filter; a pair with fewer than ``min_matches`` survivors contributes nothing.
2. **Epipolar error** (:func:`robust_sampson_loss`): for the pair (i, j) with relative pose
   ``R_ji = R_j R_i^T``, ``t_ji = t_j - R_ji t_i`` the fundamental matrix is
   ``F = K_j^-T [t_ji/|t_ji|]_x R_ji K_i^-1`` and the Sampson error of a match ``(x_i, x_j)``
   is ``(x_j^T F x_i)^2 / ((F x_i)_1^2 + (F x_i)_2^2 + (F^T x_j)_1^2 + (F^T x_j)_2^2)`` (px^2).
   It is made robust with a Cauchy (default) or Huber function of scale ``scale_px`` and
   averaged per pair, then over pairs (one number per hypothesis).
3. **Guided flow** (:func:`guided_integrate`): during the last ``last_steps`` Euler steps the
   network's body-frame angular velocity ``omega`` and translation velocity ``taudot`` (never
   the 4-vector) are corrected by ``iters`` gradient steps (torch autograd) on the robust error of
   the endpoint they imply, ``q1_hat = q_t (x) Exp((1 - t) omega)``,
   ``tau1_hat = tau_t + (1 - t) taudot``. Each gradient step is a backtracking line search run
   per hypothesis: the first trial moves the endpoint by at most ``strength * max_step_deg``
   degrees on any camera, then halves, and a trial is accepted only if it lowers that
   hypothesis' error (so the error never rises). The state is advanced with the corrected
   ``omega`` by the solver's ``q (x) Exp(omega dt)`` step, so it stays on the unit sphere.

With no usable pair at all, sampling falls back to the unguided flow with a warning.
:class:`GuidedQuacamfmPredictor` is registered as ``"quacamfm-guided"``
(spec ``quacamfm-guided:RUN_DIR[,last=10][,strength=1][,iters=2]``).
"""

from __future__ import annotations

import dataclasses
import logging
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from quacamfm.flow import integrate
from quacamfm.geometry.quaternion import quat_exp, quat_mul, quat_to_rotmat

__all__ = [
    "GuidanceConfig",
    "MatchSet",
    "sift_matches",
    "intrinsics_matrices",
    "sampson_errors",
    "robust_sampson_loss",
    "guided_integrate",
    "guided_sample",
    "GuidedQuacamfmPredictor",
]

log = logging.getLogger(__name__)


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
    ratio: float = 0.8  # Lowe's ratio test
    min_matches: int = 12  # a pair needs this many matches to contribute
    max_matches: int = 256  # per pair, the best by ratio are kept
    ransac: bool = True  # filter matches with a RANSAC fundamental matrix
    ransac_px: float = 2.0
    max_features: int = 1000  # SIFT key points per image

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


# ------------------------------------------------------------------ correspondences
def _to_gray_u8(img: Any) -> np.ndarray:
    a = img.detach().cpu().numpy() if isinstance(img, torch.Tensor) else np.asarray(img)
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = np.moveaxis(a, 0, -1)  # CHW -> HWC
    if a.dtype != np.uint8:
        a = np.clip(a.astype(np.float64) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if a.ndim == 3:
        a = a[..., :3].mean(-1).astype(np.uint8) if a.shape[-1] >= 3 else a[..., 0]
    if a.ndim != 2:
        raise ValueError(f"image must be (H, W), (H, W, C) or (C, H, W), got shape {a.shape}")
    return np.ascontiguousarray(a)


def sift_matches(images: Any, cfg: GuidanceConfig | None = None) -> MatchSet:
    """SIFT correspondences between every pair of ``images``.

    Args:
        images: ``(N, 3, H, W)`` float tensor in [0, 1] (the model crops), or a list of
            ``(H, W)`` / ``(H, W, 3)`` uint8 or float arrays.
        cfg: matching settings (``ratio``, ``min_matches``, ``max_matches``, ``ransac``...).

    Returns a :class:`MatchSet` in pixel coordinates with pixel centres at ``+0.5``.
    """
    from quacamfm.extras import require

    cv2 = require("cv2", "guidance", "SIFT matching (quacamfm-guided)")
    cfg = cfg or GuidanceConfig()
    grays = [_to_gray_u8(im) for im in images]
    n = len(grays)
    sift = cv2.SIFT_create(nfeatures=int(cfg.max_features))
    kps, descs = [], []
    for g in grays:
        kp, d = sift.detectAndCompute(g, None)
        kps.append(np.array([k.pt for k in kp], dtype=np.float64).reshape(-1, 2) + 0.5)
        descs.append(d)
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    out: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for i in range(n):
        for j in range(i + 1, n):
            di, dj = descs[i], descs[j]
            if di is None or dj is None or len(di) < 2 or len(dj) < 2:
                continue
            fwd = matcher.knnMatch(di, dj, k=2)
            bwd = {m[0].queryIdx: m[0].trainIdx for m in matcher.knnMatch(dj, di, k=2) if m}
            good = []
            for m in fwd:
                if len(m) < 2:
                    continue
                a, b = m
                if a.distance < cfg.ratio * b.distance and bwd.get(a.trainIdx) == a.queryIdx:
                    good.append((a.distance / max(b.distance, 1e-9), a.queryIdx, a.trainIdx))
            if len(good) < cfg.min_matches:
                continue
            good.sort()
            good = good[: cfg.max_matches]
            pi = kps[i][[g[1] for g in good]]
            pj = kps[j][[g[2] for g in good]]
            if cfg.ransac:
                _F, inl = cv2.findFundamentalMat(pi, pj, cv2.FM_RANSAC, cfg.ransac_px, 0.999)
                if inl is None:
                    continue
                inl = inl.ravel().astype(bool)
                pi, pj = pi[inl], pj[inl]
            if len(pi) >= cfg.min_matches:
                out[(i, j)] = (pi, pj)
    return MatchSet.from_lists(out, n, cfg.min_matches)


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


# ------------------------------------------------------------------ epipolar error
def _skew(v: torch.Tensor) -> torch.Tensor:
    z = torch.zeros_like(v[..., 0])
    return torch.stack([
        torch.stack([z, -v[..., 2], v[..., 1]], -1),
        torch.stack([v[..., 2], z, -v[..., 0]], -1),
        torch.stack([-v[..., 1], v[..., 0], z], -1),
    ], -2)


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
    i, j = matches.pairs[:, 0], matches.pairs[:, 1]
    R_ji = R[:, j] @ R[:, i].transpose(-1, -2)  # (B, P, 3, 3)
    t_ji = t[:, j] - (R_ji @ t[:, i, :, None])[..., 0]
    t_ji = t_ji / t_ji.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    E = _skew(t_ji) @ R_ji
    Kinv = torch.linalg.inv(K.to(dt))
    F = Kinv[j].transpose(-1, -2) @ E @ Kinv[i]  # (B, P, 3, 3)
    ones = torch.ones_like(matches.x_i[..., :1])
    xi = torch.cat([matches.x_i, ones], -1).to(dt)  # (P, M, 3)
    xj = torch.cat([matches.x_j, ones], -1).to(dt)
    Fx = xi @ F.transpose(-1, -2)  # (B, P, M, 3): F x_i
    Ftx = xj @ F  # F^T x_j
    num = (xj * Fx).sum(-1) ** 2
    den = Fx[..., 0] ** 2 + Fx[..., 1] ** 2 + Ftx[..., 0] ** 2 + Ftx[..., 1] ** 2
    err = num / den.clamp_min(1e-12)
    return err * matches.mask.to(dt)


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


# ------------------------------------------------------------------ guided flow
def _endpoint(q: torch.Tensor, tau: torch.Tensor, omega: torch.Tensor, taudot: torch.Tensor,
              rem: float) -> tuple[torch.Tensor, torch.Tensor]:
    q1 = quat_mul(q, quat_exp(rem * omega))
    return quat_to_rotmat(q1), tau + rem * taudot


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
        R1, t1 = _endpoint(q64, tau64, o, v, rem)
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


def guided_integrate(velocity_fn, q0: torch.Tensor, tau0: torch.Tensor, K: torch.Tensor,
                     matches: MatchSet, cfg: GuidanceConfig | None = None, steps: int = 30,
                     solver: str = "euler", record: bool = False):
    """:func:`quacamfm.flow.integrate` on the unit sphere with the velocities of the last
    ``cfg.last_steps`` steps corrected by :func:`correct_velocity`.

    ``velocity_fn(q (B, N, 4) XYZW, tau (B, N, 3), t) -> (omega (B, N, 3), taudot (B, N, 3))``.
    Returns ``(SolverResult, info)`` with ``info = {"guided": bool, "num_pairs",
    "guided_evals", "loss_first", "loss_last"}``. Without pairs it is exactly the unguided
    integration (and warns).
    """
    cfg = cfg or GuidanceConfig()
    if q0.ndim != 3 or q0.shape[-1] != 4 or tau0.shape != (*q0.shape[:2], 3):
        raise ValueError(f"q0 must be (B, N, 4) and tau0 (B, N, 3), got {tuple(q0.shape)} and "
                         f"{tuple(tau0.shape)}")
    if matches.num_frames != q0.shape[1]:
        raise ValueError(f"matches are for {matches.num_frames} frames, the state has "
                         f"{q0.shape[1]}")
    info: dict[str, Any] = {"guided": False, "num_pairs": matches.num_pairs, "guided_evals": 0,
                            "loss_first": None, "loss_last": None}
    if matches.num_pairs == 0 or cfg.last_steps == 0 or cfg.iters == 0 or cfg.strength == 0:
        if matches.num_pairs == 0:
            warnings.warn("geometric guidance: no image pair has enough matches; sampling "
                          "without guidance", RuntimeWarning, stacklevel=2)
        return integrate(velocity_fn, q0, tau0, steps=steps, method=solver, manifold="sphere",
                         record=record), info
    t_start = (steps - min(int(cfg.last_steps), steps)) / steps - 1e-9

    def field(q: torch.Tensor, tau: torch.Tensor, t: float):
        omega, taudot = velocity_fn(q, tau, t)
        if t < t_start:
            return omega, taudot
        omega, taudot, st = correct_velocity(q, tau, omega, taudot, t, K, matches, cfg)
        info["guided"] = True
        info["guided_evals"] += 1
        if info["loss_first"] is None:
            info["loss_first"] = st["loss_before"]
        info["loss_last"] = st["loss_after"]
        return omega, taudot

    res = integrate(field, q0, tau0, steps=steps, method=solver, manifold="sphere",
                    record=record)
    return res, info


def guided_sample(model: torch.nn.Module, feats: torch.Tensor, num_hypotheses: int,
                  generator: torch.Generator, K: torch.Tensor, matches: MatchSet,
                  cfg: GuidanceConfig | None = None, steps: int = 30, solver: str = "euler"):
    """Guided version of :meth:`PoseFlowModel.sample` for one sample (``feats (1, N, D)``):
    the same prior draws from ``generator``, then :func:`guided_integrate`, then
    re-canonicalisation. Returns ``(SampleOutput, info)``. Needs ``rotation_path="slerp"``."""
    from quacamfm.models.pose_flow import SampleOutput, recanonicalize

    if getattr(model.path, "manifold", None) != "sphere":
        raise ValueError("geometric guidance corrects the angular velocity: it needs a QuacamFM "
                         "model with rotation_path='slerp' (not 'lerp')")
    if feats.ndim != 3 or feats.shape[0] != 1:
        raise ValueError(f"guided_sample takes one sample, feats (1, N, D); got "
                         f"{tuple(feats.shape)}")
    k = int(num_hypotheses)
    if k < 1:
        raise ValueError(f"num_hypotheses must be >= 1, got {num_hypotheses}")
    n = feats.shape[1]
    with torch.no_grad():  # image tokens once for every step and hypothesis
        tok = model.net.frame_tokens(feats).repeat_interleave(k, dim=0)
    q0, tau0 = model.prior.sample((k, n), generator, dtype=feats.dtype, device=generator.device)
    q0, tau0 = q0.to(feats.device), tau0.to(feats.device)

    def vel(q, tau, t):
        with torch.no_grad():
            return model.velocity_from_tokens(tok, q, tau, t)

    res, info = guided_integrate(vel, q0, tau0, K, matches, cfg, steps=steps, solver=solver)
    q, tau = recanonicalize(res.q, res.tau)
    q, tau = q.reshape(1, k, n, 4), tau.reshape(1, k, n, 3)
    out = SampleOutput(q=q, tau=tau, R_cam_from_world=quat_to_rotmat(q), t_cam_from_world=tau)
    return out, info


# ------------------------------------------------------------------ predictor
def _parse_guided_arg(arg: str | None) -> tuple[str, dict[str, Any]]:
    if not arg:
        raise ValueError("method 'quacamfm-guided' needs a checkpoint: use "
                         "quacamfm-guided:RUN_DIR[,last=10][,strength=1]")
    head, *opts = arg.split(",")
    fields = {f.name: f.type for f in dataclasses.fields(GuidanceConfig)}
    alias = {"last": "last_steps", "steps": "last_steps", "guidance_steps": "last_steps"}
    out: dict[str, Any] = {}
    for o in opts:
        key, sep, val = o.partition("=")
        key = alias.get(key.strip(), key.strip())
        if not sep or key not in fields:
            raise ValueError(f"bad guidance option {o!r} in {arg!r}; use key=value with key in "
                             f"{sorted(fields)} (or 'last')")
        typ = fields[key]
        if typ == "bool":
            out[key] = val.strip().lower() in ("1", "true", "yes")
        elif typ == "str":
            out[key] = val.strip()
        else:
            try:
                out[key] = int(val) if typ == "int" else float(val)
            except ValueError:
                raise ValueError(f"guidance option {key} needs a {typ}, got {val!r}") from None
    return head, out


def _make_predictor_class():
    from quacamfm.evaluation.predictors import Prediction, QuacamfmPredictor, Timer, _check_k

    class GuidedQuacamfmPredictor(QuacamfmPredictor):
        """QuacamFM with geometric guidance: SIFT matches on the item's crops (once per item)
        and :func:`guided_sample`. ``extra`` adds ``time_matching_s``, ``time_guidance_s``
        (included in the flow time) and the guidance info; ``time_total_s`` includes the
        matching."""

        def __init__(self, model, guidance: GuidanceConfig | None = None, **kw: Any) -> None:
            kw.setdefault("name", "quacamfm-guided")
            super().__init__(model, **kw)
            self.guidance = guidance or GuidanceConfig()
            self.config = dict(self.config) | {"method": "quacamfm-guided",
                                               "guidance": dataclasses.asdict(self.guidance)}

        @classmethod
        def from_spec(cls, arg: str | None, device: str = "cpu", steps: int = 30,
                      solver: str = "euler", guidance_steps: int | None = None,
                      guidance_strength: float | None = None, **_: Any):
            path, opts = _parse_guided_arg(arg)
            if guidance_steps is not None:
                opts["last_steps"] = int(guidance_steps)
            if guidance_strength is not None:
                opts["strength"] = float(guidance_strength)
            if not Path(path).exists():
                raise FileNotFoundError(f"checkpoint or run directory not found: {path}")
            from quacamfm.training import load_checkpoint

            model, _ = load_checkpoint(path)
            return cls(model, guidance=GuidanceConfig(**opts), steps=steps, solver=solver,
                       device=device, checkpoint=str(path))

        @torch.no_grad()
        def predict(self, item: dict[str, Any], num_hypotheses: int,
                    generator: torch.Generator) -> Prediction:
            k = _check_k(num_hypotheses)
            timer = Timer(self.device)
            images = self._images(item)
            for key in ("focal_px", "principal_px"):
                if key not in item:
                    raise ValueError(f"{self.name}: the item has no '{key}' (intrinsics are "
                                     "needed for the epipolar error)")
            with timer.section("total"):
                with timer.section("matching"):
                    matches = sift_matches(images[0].cpu(), self.guidance)
                    K = intrinsics_matrices(item["focal_px"], item["principal_px"])
                with timer.section("backbone"):
                    feats = self.model.encode(images)
                t0 = time.perf_counter()
                with timer.section("flow"):
                    out, info = guided_sample(self.model, feats, k, generator, K, matches,
                                              self.guidance, steps=self.steps,
                                              solver=self.solver)
                guided_s = time.perf_counter() - t0
            R = out.R_cam_from_world[0].detach().float().cpu()
            t = out.t_cam_from_world[0].detach().float().cpu()
            valid = torch.isfinite(R).flatten(2).all(-1) & torch.isfinite(t).all(-1)
            extra = {"time_backbone_s": timer.parts["backbone"],
                     "time_flow_s": timer.parts["flow"],
                     "time_matching_s": timer.parts["matching"],
                     "time_guided_flow_s": guided_s,
                     "time_total_s": timer.parts["total"], "steps": self.steps} | {
                         f"guidance_{a}": b for a, b in info.items()}
            return Prediction(R, t, valid, extra)

    return GuidedQuacamfmPredictor


try:
    GuidedQuacamfmPredictor = _make_predictor_class()
except ImportError:  # pragma: no cover - evaluation package unavailable
    GuidedQuacamfmPredictor = None
