"""Conditional probability paths between prior and target poses.

A path maps ``(x0, x1, t)`` to a :class:`PathSample` ``(x_t, velocity)``: the point at time t
and the regression target of the velocity network. Quaternions are unit XYZW.

* :class:`SlerpPath` (QuacamFM): ``q_t = q0 (x) Exp(t omega*)`` with the constant body-frame
  angular velocity ``omega* = Log(q0^-1 (x) q1)`` (a rotation vector, shortest arc). Integrating
  ``q <- q (x) Exp(omega* dt)`` from ``q0`` over [0, 1] lands on ``q1`` (up to sign).
* :class:`LerpQuatPath` (QuacamFM-lerp): ``q_t = (1 - t) q0 + t q1`` on the plain 4-vector,
  target ``q1 - q0``. ``q_t`` is *not* unit; the solver renormalises after every step.
* :class:`TranslationLerpPath`: ``tau_t = (1 - t) tau0 + t tau1``, target ``tau1 - tau0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import ClassVar

import torch

from ..geometry.quaternion import check_unit_quat, quat_exp, quat_inv, quat_log, quat_mul
from .manifolds import NORMALIZED, SPHERE, RotationManifold

__all__ = [
    "PathSample",
    "RotationPath",
    "SlerpPath",
    "LerpQuatPath",
    "TranslationLerpPath",
    "RotationPathKind",
    "build_rotation_path",
]


@dataclass
class PathSample:
    """A point on a path and its velocity target.

    Attributes:
        x_t: ``(..., D)`` state at time t (D = 4 for XYZW quaternions, 3 for translations).
        velocity: ``(..., V)`` regression target (V = 3 angular velocity for slerp, 4 for lerp).
    """

    x_t: torch.Tensor
    velocity: torch.Tensor


def _t_like(t: torch.Tensor | float, x: torch.Tensor) -> torch.Tensor:
    t = torch.as_tensor(t, dtype=x.dtype, device=x.device)
    return t[..., None] if t.ndim == x.ndim - 1 else t


class RotationPath:
    """Interface of rotation paths. ``manifold`` is the space the state moves in
    (:class:`~quacamfm.flow.manifolds.RotationManifold`: the solver step and the endpoint);
    ``velocity_dim`` (the size of the network's rotation output) is the manifold's."""

    manifold: ClassVar[RotationManifold]
    name: ClassVar[str]

    @property
    def velocity_dim(self) -> int:
        return self.manifold.velocity_dim

    def sample(self, q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor | float) -> PathSample:
        raise NotImplementedError


class SlerpPath(RotationPath):
    """QuacamFM's geodesic path on the unit-quaternion sphere (XYZW)."""

    manifold = SPHERE
    name = "slerp"

    @staticmethod
    def angular_velocity(q0: torch.Tensor, q1: torch.Tensor) -> torch.Tensor:
        """``omega* = Log(q0^-1 (x) q1)``, ``(..., 3)`` rotation vector (radians per unit time) in
        the body frame; unchanged when q0 or q1 changes sign."""
        return quat_log(quat_mul(quat_inv(q0), q1))

    def sample(self, q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor | float) -> PathSample:
        check_unit_quat(q0, "q0")
        check_unit_quat(q1, "q1")
        omega = self.angular_velocity(q0, q1)
        q_t = quat_mul(q0, quat_exp(_t_like(t, omega) * omega))
        return PathSample(q_t, omega)


class LerpQuatPath(RotationPath):
    """QuacamFM-lerp: straight line between the 4-vectors q0 and q1 (XYZW).

    ``q1`` is first moved to the hemisphere of ``q0`` (``q1 <- sign(<q0, q1>) q1``) so the
    straight line follows the shorter of the two arcs, the fairest form of the ablation. The
    target then changes sign with the state (``q0 -> -q0`` flips it), so a network predicting it
    must see the signed quaternion.
    """

    manifold = NORMALIZED
    name = "lerp"

    def sample(self, q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor | float) -> PathSample:
        check_unit_quat(q0, "q0")
        check_unit_quat(q1, "q1")
        q1 = q1 * torch.where((q0 * q1).sum(-1, keepdim=True) < 0, -1.0, 1.0).to(q1.dtype)
        tt = _t_like(t, q0)
        return PathSample((1 - tt) * q0 + tt * q1, q1 - q0)


class TranslationLerpPath:
    """Straight line for translations ``(..., 3)``."""

    def sample(self, tau0: torch.Tensor, tau1: torch.Tensor, t: torch.Tensor | float) -> PathSample:
        if not (torch.isfinite(tau0).all() and torch.isfinite(tau1).all()):
            raise ValueError("translation path endpoints contain NaN or infinite values")
        tt = _t_like(t, tau0)
        return PathSample((1 - tt) * tau0 + tt * tau1, tau1 - tau0)


class RotationPathKind(str, Enum):
    """Registry key of the rotation paths (``--rotation-path``)."""

    SLERP = "slerp"
    LERP = "lerp"


_ROTATION_PATHS: dict[RotationPathKind, type[RotationPath]] = {
    RotationPathKind.SLERP: SlerpPath,
    RotationPathKind.LERP: LerpQuatPath,
}


def build_rotation_path(kind: RotationPathKind | str) -> RotationPath:
    """Instantiate a rotation path by name (``"slerp"`` or ``"lerp"``)."""
    try:
        return _ROTATION_PATHS[RotationPathKind(kind)]()
    except ValueError as exc:
        raise ValueError(
            f"unknown rotation path '{kind}'; choose from {[k.value for k in RotationPathKind]}"
        ) from exc
