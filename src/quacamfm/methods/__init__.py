"""Every pose method in one catalog (:mod:`.catalog`): QuacamFM, QuacamFM-lerp, PoseReg,
Diffusion, the guided flow, COLMAP, the ``medoid:`` / ``consensus:`` / ``mirrored:`` wrappers,
``ensemble:`` and the oracle / random / static references. ``predict``, ``eval``, ``bench``,
``demo`` and ``train`` all read it."""

from .catalog import (
    CATALOG,
    build_model,
    build_predictor,
    check_extras,
    checkpoint_method,
    describe_methods,
    get_method,
    learned_methods,
    load_checkpoint,
    method_of_config,
    parse_method_spec,
    spec_checkpoints,
)
from .spec import BuildContext, MethodSpec

__all__ = [
    "CATALOG",
    "BuildContext",
    "MethodSpec",
    "build_model",
    "build_predictor",
    "check_extras",
    "checkpoint_method",
    "describe_methods",
    "get_method",
    "learned_methods",
    "load_checkpoint",
    "method_of_config",
    "parse_method_spec",
    "spec_checkpoints",
]
