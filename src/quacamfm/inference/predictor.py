"""One prediction interface for every pose method (eval, predict, bench and demo use it).

A :class:`Predictor` turns one dataset item (the shared item dict of
:mod:`quacamfm.data.co3d`, ``N`` frames) into ``K`` pose hypotheses::

    pred = predictor.predict(item, num_hypotheses=K, generator=g)
    pred.R_cam_from_world  # (K, N, 3, 3) float32, OpenCV cam_from_world
    pred.t_cam_from_world  # (K, N, 3)
    pred.valid             # (K, N) bool (False: the method gave no pose for that camera)
    pred.extra             # {"time_backbone_s", "time_flow_s", "time_total_s", ...}

Predictions may live in any world frame (the metrics are similarity invariant); the
flow-matching methods return the canonical frame (reference = frame 0).

A predictor is built from a method spec by the catalog (:func:`quacamfm.methods.build_predictor`).
Optional outputs are declared, not probed: ``can_record`` says that ``predict(..., record=True)``
fills ``Prediction.R_traj`` / ``t_traj`` with the states of the whole path (for the viewer).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import torch

from quacamfm.geometry.quaternion import quat_to_rotmat

__all__ = [
    "Prediction",
    "Predictor",
    "Timer",
    "state_to_poses",
    "num_frames",
    "sync_device",
]


# ------------------------------------------------------------------ timing
def sync_device(device: torch.device | str | None) -> None:
    dev = torch.device(device) if device is not None else torch.device("cpu")
    if dev.type == "cuda" and torch.cuda.is_available():
        torch.cuda.synchronize(dev)


class Timer:
    """Accumulates wall time per named part (``perf_counter``; CUDA synchronised on GPU)."""

    def __init__(self, device: torch.device | str | None = None) -> None:
        self.device = device
        self.parts: dict[str, float] = {}

    @contextmanager
    def section(self, name: str) -> Iterator[None]:
        """Time the block and add it to ``parts[name]``."""
        sync_device(self.device)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            sync_device(self.device)
            self.parts[name] = self.parts.get(name, 0.0) + time.perf_counter() - t0


# ------------------------------------------------------------------ outputs
@dataclass
class Prediction:
    """``K`` pose hypotheses for the ``N`` cameras of one item (see the module docstring)."""

    R_cam_from_world: torch.Tensor  # (K, N, 3, 3)
    t_cam_from_world: torch.Tensor  # (K, N, 3)
    valid: torch.Tensor  # (K, N) bool
    extra: dict[str, Any] = field(default_factory=dict)
    #: ``(T, K, N, 3, 3)`` / ``(T, K, N, 3)`` states of the whole path (t = 0 .. 1), when asked
    #: for with ``record=True`` from a predictor whose ``can_record`` is True; else None
    R_traj: torch.Tensor | None = None
    t_traj: torch.Tensor | None = None

    def __post_init__(self) -> None:
        R, t, v = self.R_cam_from_world, self.t_cam_from_world, self.valid
        if R.ndim != 4 or R.shape[-2:] != (3, 3):
            raise ValueError(f"Prediction.R_cam_from_world must be (K, N, 3, 3), got "
                             f"{tuple(R.shape)}")
        k, n = R.shape[:2]
        if tuple(t.shape) != (k, n, 3):
            raise ValueError(f"Prediction.t_cam_from_world must be ({k}, {n}, 3), got "
                             f"{tuple(t.shape)}")
        if tuple(v.shape) != (k, n):
            raise ValueError(f"Prediction.valid must be ({k}, {n}), got {tuple(v.shape)}")
        if (self.R_traj is None) != (self.t_traj is None):
            raise ValueError("Prediction.R_traj and t_traj go together")
        if self.R_traj is not None and (tuple(self.R_traj.shape[1:]) != (k, n, 3, 3)
                                        or tuple(self.t_traj.shape) != (
                                            self.R_traj.shape[0], k, n, 3)):
            raise ValueError(f"Prediction.R_traj must be (T, {k}, {n}, 3, 3) and t_traj "
                             f"(T, {k}, {n}, 3), got {tuple(self.R_traj.shape)} and "
                             f"{tuple(self.t_traj.shape)}")

    @property
    def num_hypotheses(self) -> int:
        return int(self.R_cam_from_world.shape[0])


def state_to_poses(q: torch.Tensor, tau: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Flow state -> poses: unit XYZW quaternions ``(..., 4)`` (renormalised) and translations
    ``(..., 3)`` -> ``(R_cam_from_world (..., 3, 3), t_cam_from_world (..., 3))``."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return quat_to_rotmat(q), tau


# ------------------------------------------------------------------ interface
class Predictor:
    """Base class. Subclasses set ``name`` and implement :meth:`predict`.

    Attributes:
        name: label used in tables.
        needs_images: whether ``item["images"]`` must be present (datasets are otherwise built
            with ``load_images=False``, which is much faster).
        image_size: crop side the method expects (``None``: any).
        device: torch device the method runs on.
        config: JSON-able description written into ``metrics.json``.
        can_record: whether ``predict(..., record=True)`` returns the states of the path.
        reads_files: whether it reads the original image files the item points at (``paths``,
            ``frame_keys``: matching, COLMAP), not only the item's crops.
        sweepable: the settings :meth:`with_setting` changes (``steps``, ``solver``,
            ``prior_scale``), which ``--sweep`` varies; a method without the swept setting is
            evaluated once.
    """

    name: str = "predictor"
    needs_images: bool = False
    image_size: int | None = None
    #: ``predict(..., record=True)`` fills ``Prediction.R_traj`` / ``t_traj``
    can_record: bool = False
    #: reads the original image files of the item, not only its crops
    reads_files: bool = False
    #: settings a sweep may vary (none by default)
    sweepable: frozenset[str] = frozenset()

    def __init__(self, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.config: dict[str, Any] = {}

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator,
        record: bool = False,
    ) -> Prediction:
        """K hypotheses for the item; ``record=True`` needs :attr:`can_record`."""
        raise NotImplementedError

    def with_setting(self, key: str, value: Any) -> Predictor:
        """A copy of this predictor (sharing its model weights) with setting ``key`` set to
        ``value`` and recorded in its config; ``ValueError`` if it does not honour ``key``."""
        if key not in self.sweepable:
            raise ValueError(f"method {self.name!r} has no setting {key!r} to vary (it honours "
                             f"{sorted(self.sweepable)})")
        p = copy.copy(self)
        setattr(p, key, value)
        p.config = dict(self.config) | {key: value}
        return p

    def check_record(self, record: bool) -> None:
        """Refuse ``record=True`` for a predictor that cannot record (names the method)."""
        if record and not self.can_record:
            raise ValueError(f"method {self.name!r} does not record its path (can_record is "
                             "False); ask for record=False")

    def coinciding_draws(self, num_hypotheses: int) -> bool:
        """Whether ``num_hypotheses`` hypotheses would include draws that coincide by
        construction: a flow model asked for more than one draw at prior scale 0, where every
        draw starts at the prior's centre. ``False`` here (no prior is sampled); the flow
        predictors and the wrappers and ensembles around them say otherwise."""
        return False

    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, float] | None:
        """Times of the irreducible parts measured in isolation (for ``bench``): ``{"backbone_s",
        "velocity_s" (one velocity pass on all K hypotheses), "steps"}``; ``None`` if the method
        has no such split."""
        return None


def num_frames(item: dict[str, Any]) -> int:
    """``N``, the item's number of cameras (from its ground truth or its images)."""
    if "R_cam_from_world" in item:
        return int(torch.as_tensor(item["R_cam_from_world"]).shape[0])
    if "images" in item:
        return int(item["images"].shape[0])
    raise ValueError("item has neither 'R_cam_from_world' nor 'images'")
