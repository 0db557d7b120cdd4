"""``mirrored:<method>``: another method run on the left-right mirror images of an item, its
poses mirrored back (test-time mirror symmetry).

Mirroring the world in x (``S = diag(-1, 1, 1)``) and every image left-right is an exact
symmetry of the pinhole projection (:func:`quacamfm.geometry.cameras.mirror_x`): the inner
method sees the flipped crops (and, for the oracle, the mirrored ground truth and principal
points), and each of its ``cam_from_world`` poses ``(R', t')`` is returned as
``(S R' S, S t')``. ``consensus:ensemble:quacamfm:RUN+mirrored:quacamfm:RUN`` pools a model's
hypotheses on the photos and on their mirror images.

Only the item's crops are mirrored, so a method that reads the original image files
(``Predictor.reads_files``: ``quacamfm-sfm``, ``quacamfm-guided``, ``colmap``) is refused when
the wrapper is built; the keys that point at those files (``paths``, ``crop_box_px``,
``frame_keys``) are left out of the inner method's item.
"""

from __future__ import annotations

from typing import Any

import torch

from quacamfm.geometry.cameras import mirror_poses_x, mirror_principal_x

from .predictor import Prediction, Predictor
from .wrappers import WrappingPredictor

__all__ = ["MirroredPredictor", "mirror_item"]

#: item keys that refer to the original image files, not to the crops
FILE_KEYS = ("paths", "crop_box_px", "frame_keys")


def mirror_item(item: dict[str, Any]) -> dict[str, Any]:
    """The item of the mirrored scene: crops flipped left-right, ground truth (if any) and
    principal points mirrored; the keys of :data:`FILE_KEYS` left out."""
    out = {k: v for k, v in item.items() if k not in FILE_KEYS}
    if "images" in item:
        images = torch.as_tensor(item["images"])
        if images.ndim != 4:
            raise ValueError(f"mirrored: images must be (N, 3, S, S), got {tuple(images.shape)}")
        out["images"] = torch.flip(images, dims=[-1])
    if "principal_px" in item:
        if "image_hw" not in item:
            raise ValueError("mirrored: the item has principal_px but no image_hw, so the "
                             "mirrored principal points are unknown")
        width = torch.as_tensor(item["image_hw"])[..., 1]
        out["principal_px"] = mirror_principal_x(item["principal_px"], width)
    if "R_cam_from_world" in item and "t_cam_from_world" in item:
        out["R_cam_from_world"], out["t_cam_from_world"] = mirror_poses_x(
            item["R_cam_from_world"], item["t_cam_from_world"])
    return out


class MirroredPredictor(WrappingPredictor):
    """The inner predictor on :func:`mirror_item`, its poses mirrored back (module docstring).
    It does not record the path (``can_record`` is False)."""

    method = "mirrored"

    def __init__(self, inner: Predictor) -> None:
        if inner.reads_files:
            raise ValueError(f"mirrored: {inner.name!r} reads the original image files (matching "
                             "or COLMAP), which mirrored: does not mirror; wrap a method that "
                             "reads only the crops (e.g. quacamfm:RUN)")
        super().__init__(inner)
        self.can_record = False

    def prepare(self, item: dict[str, Any]) -> dict[str, Any]:
        return mirror_item(item)

    def transform(self, pred: Prediction) -> Prediction:
        R, t = mirror_poses_x(pred.R_cam_from_world, pred.t_cam_from_world)
        return Prediction(R, t, pred.valid.clone(), dict(pred.extra))
