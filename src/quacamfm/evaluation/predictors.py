"""One prediction interface for every pose method the harness evaluates.

A :class:`Predictor` turns one dataset item (the shared item dict of
:mod:`quacamfm.data.co3d`, ``N`` frames) into ``K`` pose hypotheses::

    pred = predictor.predict(item, num_hypotheses=K, generator=g)
    pred.R_cam_from_world  # (K, N, 3, 3) float32, OpenCV cam_from_world
    pred.t_cam_from_world  # (K, N, 3)
    pred.valid             # (K, N) bool (False: the method gave no pose for that camera)
    pred.extra             # {"time_backbone_s", "time_flow_s", "time_total_s", ...}

Predictions may live in any world frame (the metrics are similarity invariant); the
flow-matching methods return the canonical frame (reference = frame 0).

Registry: :data:`PREDICTORS` maps a method name to a factory ``(arg, **options) -> Predictor``
where ``arg`` is the text after ``name:`` in a method spec (``"quacamfm:RUN_DIR"``) or ``None``
and ``options`` are ``device``, ``steps``, ``solver`` (factories ignore what they do not use).
A baseline registers itself with one line::

    PREDICTORS["posereg"] = PoseRegPredictor.from_spec   # or @register_predictor("posereg")

Built in: ``"quacamfm"`` (checkpoint through :func:`quacamfm.training.load_checkpoint`),
``"oracle"`` (ground truth through the model's output conversions; scores 100) and
``"random"`` (poses drawn from the flow prior: chance level).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from quacamfm.flow.priors import PosePrior
from quacamfm.geometry.quaternion import quat_to_rotmat, rotmat_to_quat

__all__ = [
    "Prediction",
    "Predictor",
    "Timer",
    "PREDICTORS",
    "register_predictor",
    "parse_method_spec",
    "build_predictor",
    "state_to_poses",
    "QuacamfmPredictor",
    "OraclePredictor",
    "RandomPredictor",
    "WrappingPredictor",
]


# ------------------------------------------------------------------ timing
def _sync(device: torch.device | str | None) -> None:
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
        _sync(self.device)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            _sync(self.device)
            self.parts[name] = self.parts.get(name, 0.0) + time.perf_counter() - t0


# ------------------------------------------------------------------ outputs
@dataclass
class Prediction:
    """``K`` pose hypotheses for the ``N`` cameras of one item (see the module docstring)."""

    R_cam_from_world: torch.Tensor  # (K, N, 3, 3)
    t_cam_from_world: torch.Tensor  # (K, N, 3)
    valid: torch.Tensor  # (K, N) bool
    extra: dict[str, Any] = field(default_factory=dict)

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
    """

    name: str = "predictor"
    needs_images: bool = False
    image_size: int | None = None

    def __init__(self, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.config: dict[str, Any] = {}

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> Prediction:
        raise NotImplementedError

    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, float] | None:
        """Times of the irreducible parts measured in isolation (for ``bench``): ``{"backbone_s",
        "velocity_s" (one velocity pass on all K hypotheses), "steps"}``; ``None`` if the method
        has no such split."""
        return None


def _num_frames(item: dict[str, Any]) -> int:
    if "R_cam_from_world" in item:
        return int(torch.as_tensor(item["R_cam_from_world"]).shape[0])
    if "images" in item:
        return int(item["images"].shape[0])
    raise ValueError("item has neither 'R_cam_from_world' nor 'images'")


def _check_k(num_hypotheses: int) -> int:
    if int(num_hypotheses) != num_hypotheses or num_hypotheses < 1:
        raise ValueError(f"num_hypotheses must be a positive integer, got {num_hypotheses!r}")
    return int(num_hypotheses)


# ------------------------------------------------------------------ quacamfm
class QuacamfmPredictor(Predictor):
    """The flow-matching model: ``model.encode`` once, then ``model.sample`` with K hypotheses.

    Args:
        model: a :class:`quacamfm.models.pose_flow.PoseFlowModel` (or anything with the same
            ``encode`` / ``sample`` / ``velocity`` interface).
        steps: integration steps; solver: ``"euler"``, ``"heun"`` or ``"midpoint"``.
        image_size: crop size the model was trained on (default ``model.cfg.image_size``).
        name: table label.
    """

    needs_images = True

    def __init__(
        self,
        model: torch.nn.Module,
        steps: int = 30,
        solver: str = "euler",
        device: str | torch.device = "cpu",
        image_size: int | None = None,
        name: str = "quacamfm",
        checkpoint: str | None = None,
    ) -> None:
        super().__init__(device)
        if int(steps) < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.model = model.to(self.device).eval()
        self.steps = int(steps)
        self.solver = str(solver)
        cfg = getattr(model, "cfg", None)
        if image_size is None:
            image_size = getattr(cfg, "image_size", None)
        self.image_size = None if image_size is None else int(image_size)
        self.name = name
        self.config = {"method": "quacamfm", "steps": self.steps, "solver": self.solver,
                       "checkpoint": checkpoint, "image_size": self.image_size,
                       "rotation_path": getattr(cfg, "rotation_path", None),
                       "backbone": getattr(cfg, "backbone", None)}

    @classmethod
    def from_spec(cls, arg: str | None, device: str = "cpu", steps: int = 30,
                  solver: str = "euler", **_: Any) -> QuacamfmPredictor:
        """``arg``: a training run directory or checkpoint file (``quacamfm:RUN_DIR``)."""
        if not arg:
            raise ValueError("method 'quacamfm' needs a checkpoint: use quacamfm:RUN_DIR")
        path = Path(arg)
        if not path.exists():
            raise FileNotFoundError(f"checkpoint or run directory not found: {path}")
        try:
            from quacamfm.training import load_checkpoint
        except ImportError as exc:  # training package not installed / not written yet
            raise RuntimeError(f"cannot load {path}: quacamfm.training.load_checkpoint is "
                               f"unavailable ({exc})") from exc
        model, _train_cfg = load_checkpoint(path, map_location=device)
        return cls(model, steps=steps, solver=solver, device=device, checkpoint=str(path))

    def _images(self, item: dict[str, Any]) -> torch.Tensor:
        if "images" not in item:
            raise ValueError(f"{self.name}: the item has no 'images' (dataset built with "
                             "load_images=False?)")
        images = torch.as_tensor(item["images"], dtype=torch.float32)
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"{self.name}: images must be (N, 3, S, S), got {tuple(images.shape)}")
        if self.image_size is not None and tuple(images.shape[-2:]) != (self.image_size,) * 2:
            raise ValueError(f"{self.name}: images are {tuple(images.shape[-2:])} but the model "
                             f"expects {self.image_size} x {self.image_size}")
        return images.to(self.device)[None]  # (1, N, 3, S, S)

    @torch.no_grad()
    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> Prediction:
        k = _check_k(num_hypotheses)
        timer = Timer(self.device)
        images = self._images(item)
        with timer.section("total"):
            with timer.section("backbone"):
                feats = self.model.encode(images)
            with timer.section("flow"):
                out = self.model.sample(feats, k, generator, steps=self.steps, solver=self.solver,
                                        record=False)
        R = out.R_cam_from_world[0].detach().float().cpu()  # (K, N, 3, 3)
        t = out.t_cam_from_world[0].detach().float().cpu()
        valid = torch.isfinite(R).flatten(2).all(-1) & torch.isfinite(t).all(-1)
        extra = {"time_backbone_s": timer.parts["backbone"], "time_flow_s": timer.parts["flow"],
                 "time_total_s": timer.parts["total"], "steps": self.steps}
        return Prediction(R, t, valid, extra)

    @torch.no_grad()
    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, float]:
        """One backbone pass on the N images and one velocity pass on ``(K, N)`` states, each
        timed in isolation."""
        k = _check_k(num_hypotheses)
        images = self._images(item)
        timer = Timer(self.device)
        with timer.section("backbone"):
            # per-image work done once per sample: backbone and the image part of the tokens
            feats = self.model.encode(images)  # (1, N, D)
            tok = self.model.net.frame_tokens(feats)
        n = feats.shape[1]
        tok_k = tok.expand(k, n, tok.shape[-1]).contiguous()
        prior = PosePrior()
        q, tau = prior.sample((k, n), generator=generator)  # CPU generator, then move
        q, tau = q.to(self.device), tau.to(self.device)
        tt = torch.full((k,), 0.5, device=self.device)
        self.model.velocity_from_tokens(tok_k, q, tau, tt)  # warm
        with timer.section("velocity"):
            self.model.velocity_from_tokens(tok_k, q, tau, tt)
        return {"backbone_s": timer.parts["backbone"], "velocity_s": timer.parts["velocity"],
                "steps": self.steps}


# ------------------------------------------------------------------ oracle / random
class OraclePredictor(Predictor):
    """Ground truth passed through the model's output conversions (sanity check: 100 on every
    metric). The canonical targets are converted to XYZW quaternions (with a random sign per
    camera drawn from the generator, to exercise the double cover) and back via
    :func:`state_to_poses`, in float32, K times."""

    name = "oracle"

    @classmethod
    def from_spec(cls, arg: str | None, device: str = "cpu", **_: Any) -> OraclePredictor:
        if arg:
            raise ValueError(f"method 'oracle' takes no argument, got oracle:{arg}")
        return cls(device)

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> Prediction:
        k = _check_k(num_hypotheses)
        timer = Timer(self.device)
        with timer.section("total"):
            R = torch.as_tensor(item["R_cam_from_world"], dtype=torch.float32)
            t = torch.as_tensor(item["t_cam_from_world"], dtype=torch.float32)
            q = rotmat_to_quat(R)  # (N, 4) XYZW
            n = q.shape[0]
            sign = torch.randint(0, 2, (k, n, 1), generator=generator).float() * 2 - 1
            Rk, tk = state_to_poses(q[None] * sign, t[None].expand(k, n, 3).clone())
        extra = {"time_backbone_s": 0.0, "time_flow_s": 0.0, "time_total_s": timer.parts["total"]}
        return Prediction(Rk, tk, torch.ones(k, n, dtype=torch.bool), extra)


class RandomPredictor(Predictor):
    """Poses drawn from the flow prior (``q0 = Exp(theta0)``, ``theta0 ~ N(0, rot_std^2 I)``,
    ``tau0 ~ N(0, trans_std^2 I)``) with the caller's generator: chance level."""

    name = "random"

    def __init__(self, device: str | torch.device = "cpu", rot_std: float = 1.0,
                 trans_std: float = 1.0) -> None:
        super().__init__(device)
        self.prior = PosePrior(rot_std=rot_std, trans_std=trans_std)
        self.config = {"method": "random", "rot_std": rot_std, "trans_std": trans_std}

    @classmethod
    def from_spec(cls, arg: str | None, device: str = "cpu", **_: Any) -> RandomPredictor:
        if arg:
            raise ValueError(f"method 'random' takes no argument, got random:{arg}")
        return cls(device)

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> Prediction:
        k = _check_k(num_hypotheses)
        n = _num_frames(item)
        timer = Timer(self.device)
        with timer.section("total"):
            q, tau = self.prior.sample((k, n), generator=generator)
            R, t = state_to_poses(q, tau)
        extra = {"time_backbone_s": 0.0, "time_flow_s": 0.0, "time_total_s": timer.parts["total"]}
        return Prediction(R, t, torch.ones(k, n, dtype=torch.bool), extra)


# ------------------------------------------------------------------ registry
#: method name -> factory ``(arg: str | None, **options) -> Predictor``
PREDICTORS: dict[str, Callable[..., Predictor]] = {
    "quacamfm": QuacamfmPredictor.from_spec,
    "oracle": OraclePredictor.from_spec,
    "random": RandomPredictor.from_spec,
}


class WrappingPredictor(Predictor):
    """Asks an inner predictor for K hypotheses and transforms them (re-orders or aggregates),
    e.g. ``medoid:quacamfm:RUN_DIR``. Subclasses set :attr:`method` (the registry name) and
    implement :meth:`transform`; timings and :meth:`floor_parts` are the inner method's."""

    method = "wrap"

    def __init__(self, inner: Predictor) -> None:
        super().__init__(inner.device)
        self.inner = inner
        self.name = f"{self.method}({inner.name})"
        self.needs_images = inner.needs_images
        self.image_size = inner.image_size
        self.config = {"method": self.method, "inner": dict(inner.config)}

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> WrappingPredictor:
        if not arg:
            raise ValueError(f"method {cls.method!r} wraps another method: use "
                             f"{cls.method}:NAME[:ARG], e.g. {cls.method}:quacamfm:RUN_DIR")
        return cls(build_predictor(arg, **options))

    def transform(self, pred: Prediction) -> Prediction:
        raise NotImplementedError

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> Prediction:
        return self.transform(self.inner.predict(item, num_hypotheses, generator))

    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, Any] | None:
        return self.inner.floor_parts(item, num_hypotheses, generator)


def register_predictor(name: str) -> Callable:
    """Decorator: ``@register_predictor("posereg")`` on a class with ``from_spec`` or on a
    factory function adds it to :data:`PREDICTORS`."""

    def deco(obj):
        PREDICTORS[name] = obj.from_spec if hasattr(obj, "from_spec") else obj
        return obj

    return deco


def parse_method_spec(spec: str) -> tuple[str, str, str | None]:
    """``"[label=]name[:arg]"`` -> ``(label, name, arg)``.

    The default label is ``name`` or ``name:<last path component of arg>``.
    """
    s = str(spec).strip()
    if not s:
        raise ValueError("empty method spec")
    label = None
    if "=" in s.split(":", 1)[0]:
        label, s = s.split("=", 1)
        label = label.strip()
        if not label:
            raise ValueError(f"empty label in method spec {spec!r}")
    name, _, arg = s.partition(":")
    name = name.strip().lower()
    arg = arg.strip() or None
    if name not in PREDICTORS:
        raise ValueError(f"unknown method {name!r} in {spec!r}; registered: {sorted(PREDICTORS)}")
    if label is None:
        label = name if arg is None else f"{name}:{Path(arg).name or arg}"
    return label, name, arg


def build_predictor(spec: str | Predictor, **options: Any) -> Predictor:
    """Predictor from a method spec (``"quacamfm:RUN_DIR"``, ``"oracle"``, ``"lbl=random"``) or
    pass an existing :class:`Predictor` through. ``options``: ``device``, ``steps``,
    ``solver``."""
    if isinstance(spec, Predictor):
        return spec
    label, name, arg = parse_method_spec(spec)
    pred = PREDICTORS[name](arg, **options)
    if not isinstance(pred, Predictor):
        raise ValueError(f"factory of method {name!r} returned {type(pred).__name__}, "
                         "not a Predictor")
    pred.name = label
    pred.config = dict(pred.config) | {"spec": str(spec)}
    return pred


from quacamfm.baselines import register_baseline_predictors as _register_baselines  # noqa: E402

_register_baselines(PREDICTORS)
