"""The two spaces a rotation state moves in, as objects the solvers, the models and the guidance
share (instead of a string tested in each).

A :class:`RotationManifold` says how a unit quaternion ``q (..., 4)`` (XYZW, scalar last) moves
under a velocity ``v`` for a time ``dt``:

* :data:`SPHERE` (QuacamFM, the paper's QDE step): ``v (..., 3)`` is a body-frame angular velocity
  (rotation vector per unit time) and ``q <- q (x) Exp(v dt)``; the state stays on the unit
  sphere exactly.
* :data:`NORMALIZED` (QuacamFM-lerp): ``v (..., 4)`` is a plain 4-vector velocity and
  ``q <- normalize(q + v dt)``.

:meth:`RotationManifold.endpoint` is the state reached by following ``v`` for the rest of the
time, ``step(q_t, v, 1 - t)``: the endpoint reconstruction of the paper's loss and of the
geometric guidance (one formula, written once).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..geometry.quaternion import quat_exp, quat_mul

__all__ = ["RotationManifold", "SPHERE", "NORMALIZED", "MANIFOLDS", "get_manifold"]


@dataclass(frozen=True)
class RotationManifold:
    """How unit quaternions (XYZW) move; see the module docstring.

    Attributes:
        name: ``"sphere"`` or ``"normalized"``.
        velocity_dim: size of the rotation velocity (3 or 4).
    """

    name: str
    velocity_dim: int

    #: what the velocity is, for messages
    velocity_kind = "velocity"

    def step(self, q: torch.Tensor, v: torch.Tensor, dt: float | torch.Tensor) -> torch.Tensor:
        """Advance ``q (..., 4)`` by velocity ``v (..., velocity_dim)`` over ``dt`` (a float or a
        tensor broadcastable to ``v``)."""
        if v.shape[-1] != self.velocity_dim:
            raise ValueError(f"{self.name} step needs a (..., {self.velocity_dim}) "
                             f"{self.velocity_kind}, got {tuple(v.shape)}")
        return self._move(q, v * dt)

    def _move(self, q: torch.Tensor, dv: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def endpoint(self, q_t: torch.Tensor, v: torch.Tensor,
                 remaining: float | torch.Tensor) -> torch.Tensor:
        """The state at t = 1 when ``v`` is followed from ``q_t`` for ``remaining = 1 - t``
        (``q_t (x) Exp((1 - t) v)`` on the sphere, ``normalize(q_t + (1 - t) v)`` otherwise)."""
        return self.step(q_t, v, remaining)


class _Sphere(RotationManifold):
    velocity_kind = "angular velocity"

    def _move(self, q: torch.Tensor, dv: torch.Tensor) -> torch.Tensor:
        return quat_mul(q, quat_exp(dv))  # q (x) Exp(omega dt): stays on the sphere


class _Normalized(RotationManifold):
    def _move(self, q: torch.Tensor, dv: torch.Tensor) -> torch.Tensor:
        q = q + dv
        return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)


SPHERE: RotationManifold = _Sphere("sphere", 3)
NORMALIZED: RotationManifold = _Normalized("normalized", 4)
#: name -> manifold
MANIFOLDS = {m.name: m for m in (SPHERE, NORMALIZED)}


def get_manifold(manifold: RotationManifold | str) -> RotationManifold:
    """A :class:`RotationManifold` from itself or its name (``ValueError`` naming the choices)."""
    if isinstance(manifold, RotationManifold):
        return manifold
    if manifold not in MANIFOLDS:
        raise ValueError(f"unknown rotation manifold {manifold!r} (use one of {sorted(MANIFOLDS)})")
    return MANIFOLDS[manifold]
