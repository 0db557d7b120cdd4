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

from quacamfm.geometry.cameras import mirror_x

from .predictor import Prediction, Predictor

__all__ = ["MirroredPredictor", "mirror_item"]

#: item keys that refer to the original image files, not to the crops
FILE_KEYS = ("paths", "crop_box_px", "frame_keys")


def _mirror_poses(R: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(S R S, S t)``: the poses of :func:`~quacamfm.geometry.cameras.mirror_x` (an
    involution, so it also mirrors them back)."""
    R, t = torch.as_tensor(R), torch.as_tensor(t)
    R2, t2, _ = mirror_x(R, t, torch.zeros(*R.shape[:-2], 2, dtype=R.dtype), 0.0)
    return R2, t2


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
        p = torch.as_tensor(item["principal_px"])
        out["principal_px"] = p.clone()
        out["principal_px"][..., 0] = torch.as_tensor(item["image_hw"], dtype=p.dtype)[..., 1] \
            - p[..., 0]
    if "R_cam_from_world" in item and "t_cam_from_world" in item:
        out["R_cam_from_world"], out["t_cam_from_world"] = _mirror_poses(
            item["R_cam_from_world"], item["t_cam_from_world"])
    return out


class MirroredPredictor(Predictor):
    """The inner predictor on :func:`mirror_item`, its poses mirrored back (module docstring)."""

    method = "mirrored"

    def __init__(self, inner: Predictor) -> None:
        if inner.reads_files:
            raise ValueError(f"mirrored: {inner.name!r} reads the original image files (matching "
                             "or COLMAP), which mirrored: does not mirror; wrap a method that "
                             "reads only the crops (e.g. quacamfm:RUN)")
        super().__init__(inner.device)
        self.inner = inner
        self.name = f"{self.method}({inner.name})"
        self.needs_images = inner.needs_images
        self.image_size = inner.image_size
        self.can_record = False
        self.config = {"method": self.method, "inner": dict(inner.config)}

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator,
        record: bool = False,
    ) -> Prediction:
        self.check_record(record)
        p = self.inner.predict(mirror_item(item), num_hypotheses, generator)
        R, t = _mirror_poses(p.R_cam_from_world, p.t_cam_from_world)
        return Prediction(R, t, p.valid.clone(), dict(p.extra))

    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, Any] | None:
        return self.inner.floor_parts(mirror_item(item), num_hypotheses, generator)
