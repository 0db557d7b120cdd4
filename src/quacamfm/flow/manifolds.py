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

    def step(self, q: torch.Tensor, v: torch.Tensor, dt: float | torch.Tensor) -> torch.Tensor:
        """Advance ``q (..., 4)`` by velocity ``v (..., velocity_dim)`` over ``dt`` (a float or a
        tensor broadcastable to ``v``)."""
        if v.shape[-1] != self.velocity_dim:
            kind = "angular velocity" if self.name == "sphere" else "velocity"
            raise ValueError(f"{self.name} step needs a (..., {self.velocity_dim}) {kind}, got "
                             f"{tuple(v.shape)}")
        if self.name == "sphere":
            return quat_mul(q, quat_exp(v * dt))
        q = q + v * dt
        return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)

    def endpoint(self, q_t: torch.Tensor, v: torch.Tensor,
                 remaining: float | torch.Tensor) -> torch.Tensor:
        """The state at t = 1 when ``v`` is followed from ``q_t`` for ``remaining = 1 - t``
        (``q_t (x) Exp((1 - t) v)`` on the sphere, ``normalize(q_t + (1 - t) v)`` otherwise)."""
        return self.step(q_t, v, remaining)


SPHERE = RotationManifold("sphere", 3)
NORMALIZED = RotationManifold("normalized", 4)
#: name -> manifold
MANIFOLDS = {m.name: m for m in (SPHERE, NORMALIZED)}


def get_manifold(manifold: RotationManifold | str) -> RotationManifold:
    """A :class:`RotationManifold` from itself or its name (``ValueError`` naming the choices)."""
    if isinstance(manifold, RotationManifold):
        return manifold
    if manifold not in MANIFOLDS:
        raise ValueError(f"unknown rotation manifold {manifold!r} (use one of {sorted(MANIFOLDS)})")
    return MANIFOLDS[manifold]
