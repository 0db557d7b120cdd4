"""Structure from motion on pycolmap with learned or SIFT matches (layer 3).

:func:`reconstruct` gives every camera a pose: registered by the mapper (``"geometry"``),
from two-view geometry (``"two-view"``), or from the caller's prior poses aligned onto the
reconstruction (``"flow"``); see :mod:`quacamfm.sfm.pipeline`. Needs the ``matching`` extra
(``pip install "quacamfm[matching]"``: pycolmap >= 4.2 and the learned matchers).
"""

from .pipeline import reconstruct
from .result import Provenance, SfmOptions, SfmResult

__all__ = ["reconstruct", "SfmOptions", "SfmResult", "Provenance"]
