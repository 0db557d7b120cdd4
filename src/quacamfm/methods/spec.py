"""What a method is: one :class:`MethodSpec` per method, gathered in the catalog
(:mod:`quacamfm.methods.catalog`).

A spec gives the method's name, a one-line description, what its ``:ARG`` means, the optional
extras it needs (checked before any work, with the install command), and

* for a method that **learns**: its model class (a :class:`~quacamfm.models.base.PoseModel`) and
  the :class:`~quacamfm.configs.model.ModelConfig` fields it fixes (QuacamFM-lerp is the QuacamFM
  model with ``rotation_path="lerp"``: one identity, the catalog name ``quacamfm-lerp``);
* ``checkpoint_of``: the learned method whose checkpoints it runs (itself for a learned method,
  ``"quacamfm"`` for the guided flow), so the catalog loads and checks the checkpoint once for
  all of them;
* ``wraps``: it transforms another method's hypotheses (``medoid:``, ``consensus:``); the
  catalog builds the inner predictor from the rest of the spec;
* ``joins``: its argument is several method specs joined by ``+`` (``ensemble:``); the catalog
  builds each of them;
* ``build(ctx)``: the predictor, from a :class:`BuildContext`.

Method modules import only this module and the layers below, never the catalog, so the catalog
can import them all without a cycle.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from quacamfm.configs.model import ModelConfig
from quacamfm.inference.predictor import Predictor
from quacamfm.models.base import PoseModel

__all__ = ["BuildContext", "MethodSpec"]


@dataclass
class BuildContext:
    """What a spec's ``build`` gets.

    Attributes:
        label: the table label (``LABEL=`` of the spec, or a default).
        arg: the text after ``NAME:`` (for a checkpoint method, what follows the checkpoint
            path's options, see ``split_arg``), or None.
        options: run options (``device``, ``steps``, ``solver`` and method-specific ones).
        model: the loaded model of a checkpoint method (else None); checkpoint: its file.
        arg_options: options parsed out of ``arg`` by the spec's ``split_arg``.
        inner: the inner predictor of a wrapper (else None).
        members: the predictors of a joining method's specs (else empty).
    """

    label: str
    arg: str | None
    options: dict[str, Any] = field(default_factory=dict)
    model: PoseModel | None = None
    checkpoint: str | None = None
    arg_options: dict[str, Any] = field(default_factory=dict)
    inner: Predictor | None = None
    members: list[Predictor] = field(default_factory=list)

    @property
    def device(self) -> str:
        return str(self.options.get("device", "cpu"))

    def option(self, key: str, default: Any) -> Any:
        """``options[key]`` when given (not None), else ``default``."""
        value = self.options.get(key)
        return default if value is None else value


def _no_options(arg: str) -> tuple[str, dict[str, Any]]:
    return arg, {}


@dataclass(frozen=True)
class MethodSpec:
    """One method of the catalog (see the module docstring)."""

    name: str
    description: str
    build: Callable[[BuildContext], Predictor]
    #: what ``NAME:ARG`` takes (shown by ``quacamfm methods``); None: no argument
    arg: str | None = None
    #: model class of a learned method (None: nothing to train)
    model: type[PoseModel] | None = None
    #: ModelConfig fields the method fixes (applied by ``train --method``)
    config: Mapping[str, Any] = field(default_factory=dict)
    #: the learned method whose checkpoints ``NAME:CHECKPOINT`` runs (None: no checkpoint)
    checkpoint_of: str | None = None
    #: splits a checkpoint argument into ``(checkpoint path, options)``
    split_arg: Callable[[str], tuple[str, dict[str, Any]]] = _no_options
    #: ``(module, extra)`` pairs: optional dependencies, checked before any work
    extras: tuple[tuple[str, str], ...] = ()
    #: transforms the hypotheses of the method named in its argument
    wraps: bool = False
    #: its argument is several method specs joined by ``+``, each built by the catalog
    joins: bool = False
    #: it aggregates or re-orders the K hypotheses (``medoid:``, ``consensus:``), so
    #: ``predict -K`` exports its first one as it is
    aggregates: bool = False
    #: its K hypotheses are K copies of one answer (aggregating them changes nothing)
    deterministic: bool = False

    @property
    def learns(self) -> bool:
        return self.model is not None

    def model_config(self, cfg: ModelConfig) -> ModelConfig:
        """``cfg`` with the fields this method fixes (``method`` = the model family)."""
        return type(cfg).from_dict(cfg.to_dict() | dict(self.config))
