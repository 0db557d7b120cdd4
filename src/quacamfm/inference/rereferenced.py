"""``rereferenced:<method>``: another method run with frame ``N // 2`` as the reference frame,
its poses put back in the item's frame order (test-time change of reference).

The flow models single out frame 0: it carries the reference flag and defines the canonical
frame of the pose targets. The same photos with another frame first are therefore a different
input to them, and their answers differ from those on the original order by more than two
draws of the prior do. ``consensus:ensemble:quacamfm:RUN+rereferenced:quacamfm:RUN`` pools
both.

The wrapper swaps frame 0 and frame ``r = N // 2`` of every per-frame entry of the item (a
tensor or array whose first dimension is N, or a list / tuple of N entries: crops, ground truth,
intrinsics, file paths, frame keys; other entries are passed on as they are), runs the inner
method, and swaps the two cameras of every hypothesis back. Each hypothesis whose camera 0 is
valid is then re-expressed in camera 0's frame (``cam_from_world`` with camera 0 at the
identity, :func:`quacamfm.geometry.canonical.to_reference_frame`), as the flow's own outputs
are; relative poses, and so every metric, are unchanged by that step. The per-camera entries
of ``Prediction.extra`` (:data:`PER_CAMERA_EXTRA`: a consensus' spreads, the geometry's
intrinsics and camera facts) are swapped back too; the other entries (timings, per-hypothesis
lists) are passed on as they are. Items of one frame are passed on unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from quacamfm.geometry.canonical import to_reference_frame

from .predictor import Prediction, Predictor, num_frames
from .wrappers import WrappingPredictor

__all__ = ["PER_CAMERA_EXTRA", "RereferencedPredictor", "reference_index", "swap_frames"]

#: ``Prediction.extra`` entries that hold one value per camera, in the item's frame order
#: (``consensus:`` / ``medoid:`` spreads, ``quacamfm-sfm`` / ``colmap`` intrinsics and facts)
PER_CAMERA_EXTRA = ("spread_deg", "focal_px", "principal_px", "cameras_info")


def reference_index(n: int) -> int:
    """The frame that becomes the reference of an item of ``n`` frames: ``n // 2``."""
    return int(n) // 2


def _swapped(value: Any, r: int) -> Any:
    if torch.is_tensor(value) or isinstance(value, np.ndarray):
        out = value.clone() if torch.is_tensor(value) else value.copy()
        out[0], out[r] = value[r], value[0]
        return out
    out = list(value)
    out[0], out[r] = out[r], out[0]
    return type(value)(out) if isinstance(value, tuple) else out


def swap_frames(item: dict[str, Any], r: int) -> dict[str, Any]:
    """A new item with frames 0 and ``r`` exchanged in every per-frame entry (module
    docstring); ``item`` itself is not changed."""
    n = num_frames(item)
    if not 0 <= r < n:
        raise ValueError(f"rereferenced: frame {r} is not one of the item's {n} frames")
    out: dict[str, Any] = {}
    for key, value in item.items():
        array = torch.is_tensor(value) or isinstance(value, np.ndarray)
        per_frame = ((array and value.ndim >= 1 and value.shape[0] == n)
                     or (isinstance(value, (list, tuple)) and len(value) == n))
        out[key] = _swapped(value, r) if per_frame and r != 0 else value
    return out


class RereferencedPredictor(WrappingPredictor):
    """The inner predictor with frame ``N // 2`` first, its cameras put back in order and
    re-expressed in camera 0's frame (module docstring). It does not record the path
    (``can_record`` is False)."""

    method = "rereferenced"

    def __init__(self, inner: Predictor) -> None:
        super().__init__(inner)
        self.can_record = False

    def prepare(self, item: dict[str, Any]) -> dict[str, Any]:
        return swap_frames(item, reference_index(num_frames(item)))

    def transform(self, pred: Prediction) -> Prediction:
        n = pred.R_cam_from_world.shape[1]
        r = reference_index(n)
        if r == 0:
            return pred
        perm = list(range(n))
        perm[0], perm[r] = r, 0
        R = pred.R_cam_from_world[:, perm]
        t = pred.t_cam_from_world[:, perm]
        valid = pred.valid[:, perm].clone()
        R_ref, t_ref = to_reference_frame(R, t, ref=0)
        keep = valid[:, 0]  # a hypothesis without camera 0 stays in the inner method's frame
        R = torch.where(keep[:, None, None, None], R_ref, R)
        t = torch.where(keep[:, None, None], t_ref, t)
        extra = dict(pred.extra)
        for key in PER_CAMERA_EXTRA:
            value = extra.get(key)
            if isinstance(value, (list, tuple)) and len(value) == n:
                extra[key] = _swapped(value, r)
        return Prediction(R, t, valid, extra)
