"""Ablation sweeps: one evaluation over several settings of the flow-matching predictors.

``--sweep steps=20,30,50,80`` (integration steps), ``--sweep solver=euler,heun,midpoint``
(ODE solver), ``--sweep prior_scale=0,0.5,1`` (scale of the flow's prior draws) and
``--sweep backbone=RUN_A,RUN_B`` (a list of checkpoints, e.g. trained with different
backbones). Each setting becomes one method row labelled ``"<method> [key=value]"``; methods
that do not honour the swept setting (not in their
:attr:`~quacamfm.inference.predictor.Predictor.sweepable`: ``oracle``, ``random``, the trunk
baselines PoseReg and Diffusion, whose steps are fixed, the non-flow models for
``prior_scale``) are evaluated once. Wrappers (``consensus:``, ``mirrored:``, ``ensemble:``)
pass the setting on to the flows inside them. A ``backbone`` sweep replaces the plain flow
models by the listed checkpoints and keeps every other method once. Frame-count sweeps are
``--frames 3:20`` (see :func:`run_eval`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quacamfm.flow import check_prior_scale
from quacamfm.flow.solvers import SOLVERS
from quacamfm.inference.predictor import Predictor
from quacamfm.methods import build_predictor

from .report import write_report
from .runner import run_eval

__all__ = ["SWEEP_KEYS", "parse_sweep", "expand_sweep", "run_sweep"]

#: sweepable settings
SWEEP_KEYS = ("steps", "solver", "prior_scale", "backbone")


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """``"steps=20,30"`` -> ``("steps", [20, 30])``; ValueError names the bad part."""
    key, sep, vals = str(text).partition("=")
    key = key.strip().lower()
    if not sep or key not in SWEEP_KEYS:
        raise ValueError(f"sweep must be KEY=V1,V2,... with KEY one of {list(SWEEP_KEYS)}, "
                         f"got {text!r}")
    values = [v.strip() for v in vals.split(",") if v.strip()]
    if not values:
        raise ValueError(f"sweep {text!r} lists no values")
    if key == "steps":
        try:
            ints = [int(v) for v in values]
        except ValueError:
            raise ValueError(f"sweep steps values must be integers, got {vals!r}") from None
        if any(v < 1 for v in ints):
            raise ValueError(f"sweep steps values must be >= 1, got {vals!r}")
        return key, ints
    if key == "solver":
        bad = [v for v in values if v.lower() not in SOLVERS]
        if bad:
            raise ValueError(f"unknown solver(s) {bad} in sweep; expected {list(SOLVERS)}")
        return key, [v.lower() for v in values]
    if key == "prior_scale":
        out = []
        for v in values:
            try:
                out.append(check_prior_scale(float(v)))
            except ValueError:
                raise ValueError(f"sweep prior_scale values must be numbers in [0, 1], got "
                                 f"{v!r} in {vals!r}") from None
        return key, out
    for v in values:
        if not Path(v).exists():
            raise FileNotFoundError(f"sweep backbone: checkpoint or run directory not found: {v}")
    return key, values


def expand_sweep(
    methods: Sequence[str | Predictor],
    sweep: str | tuple[str, Sequence[Any]],
    **options: Any,
) -> list[Predictor]:
    """Predictors of a sweep (see the module docstring). ``options``: ``device``, ``steps``,
    ``solver``, ``prior_scale`` defaults for the methods."""
    key, values = parse_sweep(sweep) if isinstance(sweep, str) else (sweep[0], list(sweep[1]))
    out: list[Predictor] = []
    if key == "backbone":
        for m in methods:  # the methods other than the plain flow models still appear once
            p = build_predictor(m, **options)
            if not getattr(p, "has_prior_scale", False):  # a flow model's declared capability
                out.append(p)
        for v in values:
            p = build_predictor(f"quacamfm:{v}", **options)
            p.name = f"quacamfm [backbone={Path(v).name or v}]"
            p.config = dict(p.config) | {"backbone_checkpoint": str(v)}
            out.append(p)
        return out
    for m in methods:
        base = build_predictor(m, **options)
        if key not in base.sweepable:
            out.append(base)
            continue
        for v in values:
            p = base.with_setting(key, v)  # shares the model weights
            p.name = f"{base.name} [{key}={v}]"
            out.append(p)
    return out


def run_sweep(methods: Sequence[str | Predictor], sweep: str, dataset_spec: Any,
              **kwargs: Any) -> dict[str, Any]:
    """:func:`run_eval` over the predictors of :func:`expand_sweep` (``kwargs`` as run_eval's)."""
    opts = {k: kwargs[k] for k in ("device", "steps", "solver", "prior_scale") if k in kwargs}
    preds = expand_sweep(methods, sweep, **opts)
    out_dir = kwargs.pop("out_dir", None)
    res = run_eval(preds, dataset_spec, **kwargs)
    res["config"]["sweep"] = str(sweep)
    if out_dir is not None:
        res["files"] = write_report(res, out_dir)
    return res
