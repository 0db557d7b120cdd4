"""Optional extras (``pip install "quacamfm[EXTRA]"``): import one, or say how to install it.

=============  ==========================  =====================================
extra          module                      used by
=============  ==========================  =====================================
``colmap``     ``pycolmap``                the COLMAP baseline (``--method colmap``)
``guidance``   ``cv2`` (OpenCV)            ``quacamfm-guided``'s OpenCV SIFT path
``tensorboard`` ``torch.utils.tensorboard``  TensorBoard logging of ``train``
=============  ==========================  =====================================

``pip install -e ".[dev]"`` installs all of them (the test suite exercises each).
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MissingExtraError", "require", "EXTRAS"]

#: extra -> the module it provides
EXTRAS = {"colmap": "pycolmap", "guidance": "cv2", "tensorboard": "tensorboard"}


class MissingExtraError(RuntimeError):
    """An optional dependency is not installed; the message names the install command."""


def require(module: str, extra: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingExtraError` naming
    ``pip install "quacamfm[EXTRA]"`` and what needs it (``purpose``)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{purpose} needs the optional package {module!r}, which is not installed "
            f"({exc}); install it with: pip install \"quacamfm[{extra}]\"") from exc
