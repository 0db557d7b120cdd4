"""ODE solvers for the joint (rotation, translation) flow.

Rotation states are unit quaternions (XYZW) moved by one of two steps:

* :data:`~quacamfm.flow.manifolds.SPHERE` (QuacamFM, the paper's QDE step):
  ``q <- q (x) Exp(omega dt)`` with ``omega`` a body-frame angular velocity (rotation vector per
  unit time). Stays on the unit sphere exactly.
* :data:`~quacamfm.flow.manifolds.NORMALIZED` (QuacamFM-lerp): ``q <- normalize(q + qdot dt)``
  on the plain 4-vector.

Translations use the additive step ``tau <- tau + taudot dt``.

Methods: ``euler`` (the paper's), and two second-order schemes the paper does not have:
``heun`` (predictor-corrector, averaging the two velocities) and ``midpoint``. On the sphere the
predictor is itself a manifold step, so every intermediate state is a unit quaternion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import torch

from .manifolds import SPHERE, RotationManifold, get_manifold

__all__ = [
    "DEFAULT_SOLVER",
    "SOLVERS",
    "SolverMethod",
    "SolverResult",
    "integrate",
    "rotation_step",
]

VelocityFn = Callable[[torch.Tensor, torch.Tensor, float], tuple[torch.Tensor, torch.Tensor]]


class SolverMethod(str, Enum):
    EULER = "euler"
    HEUN = "heun"
    MIDPOINT = "midpoint"


#: solver names (the values of :class:`SolverMethod`), as CLI options and sweeps accept them
SOLVERS: tuple[str, ...] = tuple(m.value for m in SolverMethod)
#: the paper's solver
DEFAULT_SOLVER: str = SolverMethod.EULER.value


@dataclass
class SolverResult:
    """Result of :func:`integrate`.

    Attributes:
        q: ``(..., 4)`` final unit quaternions, XYZW.
        tau: ``(..., 3)`` final translations.
        q_traj: ``(steps + 1, ..., 4)`` every state from t = 0 to 1, or ``None`` unless recorded.
        tau_traj: ``(steps + 1, ..., 3)`` or ``None``.
        times: ``(steps + 1,)`` time grid.
    """

    q: torch.Tensor
    tau: torch.Tensor
    q_traj: torch.Tensor | None
    tau_traj: torch.Tensor | None
    times: torch.Tensor


def rotation_step(q: torch.Tensor, v: torch.Tensor, dt: float,
                  manifold: RotationManifold | str) -> torch.Tensor:
    """Advance XYZW quaternions ``q (..., 4)`` by velocity ``v`` over ``dt`` on ``manifold``
    (:data:`~quacamfm.flow.manifolds.SPHERE`: ``v (..., 3)``, ``q (x) Exp(v dt)``;
    :data:`~quacamfm.flow.manifolds.NORMALIZED`: ``v (..., 4)``, ``normalize(q + v dt)``)."""
    return get_manifold(manifold).step(q, v, dt)


def integrate(
    velocity_fn: VelocityFn,
    q0: torch.Tensor,
    tau0: torch.Tensor,
    steps: int = 30,
    method: SolverMethod | str = SolverMethod.EULER,
    manifold: RotationManifold | str = SPHERE,
    record: bool = False,
    t0: float = 0.0,
    t1: float = 1.0,
) -> SolverResult:
    """Integrate ``velocity_fn(q_t, tau_t, t) -> (v_rot, v_trans)`` from ``t0`` to ``t1``.

    Args:
        velocity_fn: returns the rotation velocity (``(..., 3)`` for ``sphere``, ``(..., 4)`` for
            ``normalized``) and the translation velocity ``(..., 3)`` at time ``t`` (a float).
        q0: ``(..., 4)`` initial unit quaternions (XYZW). tau0: ``(..., 3)``.
        steps: number of uniform steps (>= 1); ``heun``/``midpoint`` evaluate twice per step.
        record: keep the whole trajectory (for the viewer and figures).
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    method = SolverMethod(method)
    manifold = get_manifold(manifold)
    if q0.shape[:-1] != tau0.shape[:-1]:
        raise ValueError(f"q0 {tuple(q0.shape)} and tau0 {tuple(tau0.shape)} batch shapes differ")
    times = torch.linspace(t0, t1, steps + 1, dtype=torch.float64)
    q, tau = q0, tau0
    q_traj, tau_traj = ([q], [tau]) if record else (None, None)
    for k in range(steps):
        t, dt = float(times[k]), float(times[k + 1] - times[k])
        v_r, v_t = velocity_fn(q, tau, t)
        if method is SolverMethod.EULER:
            q, tau = manifold.step(q, v_r, dt), tau + v_t * dt
        elif method is SolverMethod.HEUN:
            q_p, tau_p = manifold.step(q, v_r, dt), tau + v_t * dt
            v_r2, v_t2 = velocity_fn(q_p, tau_p, t + dt)
            q = manifold.step(q, 0.5 * (v_r + v_r2), dt)
            tau = tau + 0.5 * (v_t + v_t2) * dt
        else:  # midpoint
            q_m, tau_m = manifold.step(q, v_r, dt / 2), tau + v_t * dt / 2
            v_r2, v_t2 = velocity_fn(q_m, tau_m, t + dt / 2)
            q, tau = manifold.step(q, v_r2, dt), tau + v_t2 * dt
        if record:
            q_traj.append(q)
            tau_traj.append(tau)
    return SolverResult(
        q=q,
        tau=tau,
        q_traj=torch.stack(q_traj) if record else None,
        tau_traj=torch.stack(tau_traj) if record else None,
        times=times.to(q0.dtype),
    )
