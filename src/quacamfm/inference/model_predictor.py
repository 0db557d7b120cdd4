"""Predictors of the learnt pose models (:class:`~quacamfm.models.base.PoseModel`).

:class:`ModelPredictor` encodes the N images once, then samples K hypotheses with the model's
``sample`` (the flow of QuacamFM / QuacamFM-lerp, the DDPM of Diffusion, the one pass of
PoseReg). :class:`TrunkModelPredictor` is the same for the trunk baselines, whose step count is
fixed by the model and whose per-step cost is one trunk pass. Poses are OpenCV
``cam_from_world`` in the model's canonical frame (camera 0 = identity); quaternions XYZW.
"""

from __future__ import annotations

import logging
from typing import Any

import torch

from quacamfm.flow import PosePrior, SolverMethod, check_prior_scale
from quacamfm.flow.solvers import DEFAULT_SOLVER
from quacamfm.geometry.quaternion import quat_to_rotmat
from quacamfm.models.base import PoseModel, SampleOutput, check_num_hypotheses
from quacamfm.models.camera_input import item_focal_ndc

from .predictor import Prediction, Predictor, Timer

__all__ = ["ModelPredictor", "TrunkModelPredictor", "item_images"]

log = logging.getLogger(__name__)


def item_images(item: dict[str, Any], name: str, image_size: int | None) -> torch.Tensor:
    """``item["images"] (N, 3, S, S)`` float, checked against the model's crop ``image_size``
    (``ValueError`` naming the method ``name`` otherwise)."""
    if "images" not in item:
        raise ValueError(f"{name}: the item has no 'images' (dataset built with "
                         "load_images=False?)")
    images = torch.as_tensor(item["images"], dtype=torch.float32)
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"{name}: images must be (N, 3, S, S), got {tuple(images.shape)}")
    if image_size is not None and tuple(images.shape[-2:]) != (image_size,) * 2:
        raise ValueError(f"{name}: images are {tuple(images.shape[-2:])} but the model "
                         f"expects {image_size} x {image_size}")
    return images


class ModelPredictor(Predictor):
    """A pose model: ``model.encode`` once, then ``model.sample`` with K hypotheses.

    Args:
        model: a :class:`~quacamfm.models.base.PoseModel`.
        steps: integration steps; solver: a :class:`~quacamfm.flow.SolverMethod` name.
        prior_scale: scale of the prior's draws in [0, 1] (flow models only,
            :meth:`~quacamfm.flow.PosePrior.sample`; 1, the paper's sampling, by default).
        image_size: crop size the model was trained on (default ``model.cfg.image_size``).
        name: table label; method: catalog name (``config["method"]``); checkpoint: its file.
    """

    needs_images = True

    def __init__(
        self,
        model: PoseModel,
        steps: int = 30,
        solver: str = DEFAULT_SOLVER,
        device: str | torch.device = "cpu",
        image_size: int | None = None,
        name: str = "quacamfm",
        checkpoint: str | None = None,
        method: str | None = None,
        prior_scale: float = 1.0,
    ) -> None:
        super().__init__(device)
        if int(steps) != steps or int(steps) < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        self.model = model.to(self.device).eval()
        self.prior_scale = check_prior_scale(prior_scale)
        if self.prior_scale != 1.0 and not self.has_prior_scale:
            raise ValueError(f"{name}: prior scale {prior_scale!r} applies to the flow models "
                             f"(quacamfm, quacamfm-lerp) only; {method or name} samples "
                             "without that prior")
        self.steps = int(steps)
        self.solver = SolverMethod(solver).value
        cfg = getattr(model, "cfg", None)
        if image_size is None:
            image_size = getattr(cfg, "image_size", None)
        self.image_size = None if image_size is None else int(image_size)
        self.can_record = bool(getattr(model, "can_record", False))
        self.name = name
        self._warned_guess = False
        self.config = {"method": method or name, "steps": self.steps, "solver": self.solver,
                       "checkpoint": checkpoint, "image_size": self.image_size,
                       "rotation_path": getattr(cfg, "rotation_path", None),
                       "backbone": getattr(cfg, "backbone", None)}
        if self.has_prior_scale:
            self.config["prior_scale"] = self.prior_scale

    @property
    def has_prior_scale(self) -> bool:
        """Whether ``prior_scale`` applies: the model's declared capability."""
        return bool(getattr(self.model, "has_prior_scale", False))

    def coinciding_draws(self, num_hypotheses: int) -> bool:
        """A flow model at prior scale 0 asked for K > 1 draws: they start alike and coincide."""
        return self.has_prior_scale and self.prior_scale == 0.0 and int(num_hypotheses) > 1

    @property
    def sweepable(self) -> frozenset[str]:  # type: ignore[override]
        """``steps`` and ``solver`` (the integration), and ``prior_scale`` for a flow model."""
        return frozenset({"steps", "solver"} | ({"prior_scale"} if self.has_prior_scale else set()))

    def images(self, item: dict[str, Any]) -> torch.Tensor:
        """``(1, N, 3, S, S)`` on the predictor's device."""
        return item_images(item, self.name, self.image_size).to(self.device)[None]

    def encode(self, item: dict[str, Any]) -> torch.Tensor:
        """The model's input ``(1, N, D)`` for the item: ``model.encode`` of its images, with
        the focal lengths of its crop intrinsics for a focal-conditioned model."""
        focal = None
        if getattr(self.model, "focal_input", False):
            try:
                focal = item_focal_ndc(item)[None].to(self.device)
            except ValueError as e:
                raise ValueError(f"{self.name}: {e}") from None
            if item.get("focal_guessed") and not self._warned_guess:
                self._warned_guess = True
                log.warning("%s is focal-conditioned and these photos' focal lengths are a "
                            "guess, not a calibration: its poses depend on the guess", self.name)
        return self.model.encode(self.images(item), focal)

    def sample(self, feats: torch.Tensor, k: int, generator: torch.Generator, record: bool,
               item: dict[str, Any]) -> tuple[SampleOutput, dict[str, Any]]:
        """``model.sample`` on the encoded item, and facts for ``Prediction.extra`` (a subclass
        may wrap the velocity field)."""
        out = self.model.sample(feats, k, generator, steps=self.steps, solver=self.solver,
                                record=record, **self.sample_options())
        return out, {}

    def sample_options(self) -> dict[str, Any]:
        """Keyword arguments of ``model.sample`` beyond the common ones: ``prior_scale`` for a
        flow model (read at call time, so a sweep may set the attribute)."""
        return {"prior_scale": self.prior_scale} if self.has_prior_scale else {}

    @torch.no_grad()
    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator,
        record: bool = False,
    ) -> Prediction:
        k = check_num_hypotheses(num_hypotheses)
        self.check_record(record)
        timer = Timer(self.device)
        with timer.section("total"):
            with timer.section("backbone"):
                feats = self.encode(item)
            with timer.section("flow"):
                out, info = self.sample(feats, k, generator, record, item)
        R = out.R_cam_from_world[0].detach().float().cpu()  # (K, N, 3, 3)
        t = out.t_cam_from_world[0].detach().float().cpu()
        valid = torch.isfinite(R).flatten(2).all(-1) & torch.isfinite(t).all(-1)
        extra = {"time_backbone_s": timer.parts["backbone"], "time_flow_s": timer.parts["flow"],
                 "time_total_s": timer.parts["total"], "steps": self.steps}
        extra |= info
        R_traj = t_traj = None
        if record:
            q = out.q_traj[:, 0].detach().double().cpu()
            R_traj = quat_to_rotmat(q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12))
            t_traj = out.tau_traj[:, 0].detach().double().cpu()
        return Prediction(R, t, valid, extra, R_traj, t_traj)

    @torch.no_grad()
    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, float]:
        """One backbone pass on the N images and one velocity pass on ``(K, N)`` states, each
        timed in isolation."""
        k = check_num_hypotheses(num_hypotheses)
        timer = Timer(self.device)
        with timer.section("backbone"):
            # per-image work done once per sample: backbone and the image part of the tokens
            feats = self.encode(item)  # (1, N, D)
            tok = self.model.net.frame_tokens(feats)
        n = feats.shape[1]
        tok_k = tok.expand(k, *tok.shape[1:]).contiguous()  # frame or patch tokens
        q, tau = PosePrior().sample((k, n), generator=generator)  # CPU generator, then move
        q, tau = q.to(self.device), tau.to(self.device)
        tt = torch.full((k,), 0.5, device=self.device)
        self.model.velocity_from_tokens(tok_k, q, tau, tt)  # warm
        with timer.section("velocity"):
            self.model.velocity_from_tokens(tok_k, q, tau, tt)
        return {"backbone_s": timer.parts["backbone"], "velocity_s": timer.parts["velocity"],
                "steps": self.steps}


class TrunkModelPredictor(ModelPredictor):
    """A trunk baseline (PoseReg, Diffusion): the step count is the model's (``num_steps``,
    1 for a one-pass regressor), and the per-step cost is one trunk pass."""

    def __init__(self, model: PoseModel, **kw: Any) -> None:
        kw["steps"] = int(getattr(model, "num_steps", 1))
        super().__init__(model, **kw)
        self.config = dict(self.config) | {"steps": self.steps}

    @property
    def sweepable(self) -> frozenset[str]:  # type: ignore[override]
        """None: the model fixes its steps and ignores the solver and the prior scale."""
        return frozenset()

    @torch.no_grad()
    def floor_parts(self, item: dict[str, Any], num_hypotheses: int,
                    generator: torch.Generator) -> dict[str, float]:
        """One backbone pass and one trunk pass on ``(K, N)`` inputs."""
        k = check_num_hypotheses(num_hypotheses)
        timer = Timer(self.device)
        with timer.section("backbone"):  # and the per-sample trunk input, done once
            inputs = self.model.trunk_inputs(self.encode(item))
        fk = inputs.expand(k, *inputs.shape[1:]).contiguous()
        self.model.trunk_pass(fk, generator)  # warm
        with timer.section("velocity"):
            self.model.trunk_pass(fk, generator)
        return {"backbone_s": timer.parts["backbone"], "velocity_s": timer.parts["velocity"],
                "steps": self.steps}
