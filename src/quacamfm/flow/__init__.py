"""Flow matching on camera poses: priors, probability paths and ODE solvers.

Rotations are unit quaternions in XYZW order (scalar last); translations are 3-vectors.
"""

from .manifolds import MANIFOLDS, NORMALIZED, SPHERE, RotationManifold, get_manifold
from .paths import (
    LerpQuatPath,
    PathSample,
    RotationPath,
    SlerpPath,
    TranslationLerpPath,
    build_rotation_path,
)
from .priors import PosePrior, check_prior_scale
from .solvers import SolverMethod, SolverResult, integrate

__all__ = [
    "MANIFOLDS",
    "NORMALIZED",
    "SPHERE",
    "RotationManifold",
    "get_manifold",
    "SolverMethod",
    "PosePrior",
    "check_prior_scale",
    "PathSample",
    "RotationPath",
    "SlerpPath",
    "LerpQuatPath",
    "TranslationLerpPath",
    "build_rotation_path",
    "integrate",
    "SolverResult",
]
