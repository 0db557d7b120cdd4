"""The files of a ``quacamfm predict`` export, one writer each, each file written once.

Every writer takes the exported cameras as :class:`~quacamfm.io.NamedCameras` (names +
:class:`~quacamfm.geometry.cameras.Cameras`: OpenCV ``cam_from_world``, intrinsics in pixels of
the original photos) and writes into the staging folder of :func:`quacamfm.app.predict.
predict_folder` (published into ``OUT`` only once complete)::

    cameras.json      project JSON (quacamfm-cameras v1) with the prediction facts
    colmap/           COLMAP text model (skipped, with a warning, for names with whitespace)
    transforms.json   nerfstudio, file_path relative to OUT
    viewer.html       offline 3-D viewer of the cameras and the recorded flow
    figures/*.png     frustums, flow trajectory per method
    score.json        when the photos have ground truth
    prediction.json   run facts and the manifest of the files written (``written``)
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from quacamfm.io import NamedCameras, write_cameras
from quacamfm.io.nerfstudio import write_transforms_json
from quacamfm.io.quacamfm_json import write_quacamfm_json
from quacamfm.utils import atomic_write_json
from quacamfm.viz.figures import plot_frustums, plot_trajectory
from quacamfm.viz.viewer import thumbnail_data_uri, write_viewer

__all__ = [
    "ViewerRun",
    "write_cameras_json",
    "write_colmap",
    "write_transforms",
    "write_viewer_page",
    "write_figures",
    "write_json",
]


@dataclass
class ViewerRun:
    """One method in the viewer and the figures: ``R_traj (T, N, 3, 3)``, ``t_traj (T, N, 3)``
    its recorded path (T = 1 without one), the last state its exported cameras."""

    label: str
    R_traj: torch.Tensor
    t_traj: torch.Tensor

    def thinned(self, max_states: int = 61) -> dict[str, torch.Tensor]:
        """At most ``max_states`` states of the path (first and last kept), for the viewer."""
        T = self.R_traj.shape[0]
        if T <= max_states:
            return {"R": self.R_traj, "t": self.t_traj}
        idx = torch.linspace(0, T - 1, max_states).round().long().unique()
        return {"R": self.R_traj[idx], "t": self.t_traj[idx], "times": idx.double() / (T - 1)}


def write_cameras_json(tmp: Path, named: NamedCameras, facts: dict[str, Any]) -> str:
    """``cameras.json`` with ``{"prediction": facts}``."""
    write_quacamfm_json(tmp / "cameras.json", named, {"prediction": facts})
    return "cameras.json"


def write_colmap(tmp: Path, named: NamedCameras) -> str | None:
    """``colmap/`` (cameras.txt, images.txt, empty points3D.txt); ``None`` when a name has
    whitespace, which COLMAP's text format cannot hold (the other exports are still written)."""
    spaced = [nm for nm in named.names if any(c.isspace() for c in nm)]
    if spaced:
        warnings.warn(f"colmap/ is not written: COLMAP text models cannot hold image names "
                      f"with whitespace ({spaced[:3]}); rename those photos to get it",
                      stacklevel=2)
        return None
    write_cameras(tmp / "colmap", named, fmt="colmap")
    return "colmap/"


def write_transforms(tmp: Path, named: NamedCameras, photo_folder: Path, out: Path) -> str:
    """``transforms.json`` whose ``file_path`` entries point at the photos, relative to OUT."""
    rel = os.path.relpath(photo_folder.resolve(), out.resolve())
    write_transforms_json(tmp / "transforms.json", named, image_dir=rel.replace(os.sep, "/"))
    return "transforms.json"


def write_viewer_page(tmp: Path, named: NamedCameras, runs: list[ViewerRun], paths: list[Path],
                      gt: NamedCameras | None, uncertainty_deg: torch.Tensor | None,
                      title: str, notes: list[str], thumb_px: int = 96) -> str:
    """``viewer.html``: every run's path on the exported cameras' intrinsics, the ground truth
    (dashed, aligned) when it covers every camera, each camera's provenance and confidence
    facts when ``named.info`` has them (:mod:`quacamfm.viz.camera_info`)."""
    cams = named.cameras
    thumbs = [thumbnail_data_uri(p, thumb_px) for p in paths]
    write_viewer(tmp / "viewer.html", named.names, {r.label: r.thinned() for r in runs},
                 cams.focal_px, cams.principal_px, cams.image_hw, thumbs,
                 gt=_gt_pose(gt, named), uncertainty_deg=uncertainty_deg, title=title,
                 notes=notes, cameras_info=named.info)
    return "viewer.html"


def write_figures(tmp: Path, named: NamedCameras, runs: list[ViewerRun],
                  gt: NamedCameras | None, title: str) -> list[str]:
    """``figures/frustums.png`` (the exported cameras) and a trajectory figure per run that
    recorded its path."""
    cams = named.cameras
    (tmp / "figures").mkdir()
    plot_frustums(tmp / "figures" / "frustums.png", cams.R_cam_from_world,
                  cams.t_cam_from_world, cams.focal_px, cams.principal_px, cams.image_hw,
                  gt=_gt_pose(gt, named), title=f"{runs[0].label}: {title}", names=named.names)
    files = ["figures/frustums.png"]
    for r in runs:
        if r.R_traj.shape[0] > 1:
            fn = f"trajectory_{r.label}.png" if len(runs) > 1 else "trajectory.png"
            plot_trajectory(tmp / "figures" / fn, r.R_traj, r.t_traj,
                            title=f"{r.label} flow: {title}")
            files.append(f"figures/{fn}")
    return files


def write_json(tmp: Path, name: str, obj: dict[str, Any]) -> str:
    """A JSON file of the export (``score.json``, ``prediction.json``)."""
    atomic_write_json(tmp / name, obj)
    return name


def _gt_pose(gt: NamedCameras | None, named: NamedCameras):
    """The ground truth in the order of ``named`` when it covers every camera, else None."""
    if gt is None or sorted(gt.names) != sorted(named.names):
        return None
    idx = [gt.names.index(n) for n in named.names]
    return gt.cameras.R_cam_from_world[idx], gt.cameras.t_cam_from_world[idx]
