"""Predictors that transform another predictor's K hypotheses: ``medoid:`` and ``consensus:``.

A wrapper asks its inner predictor for K hypotheses (of the item, or of the item its
:meth:`~WrappingPredictor.prepare` makes) and re-orders, aggregates or maps them; the
harness' ``"first"`` selection then reports the medoid (or the consensus) of K. Timings,
:meth:`~quacamfm.inference.predictor.Predictor.floor_parts`, image needs and the ability to
record the path are the inner method's.
"""

from __future__ import annotations

import copy
from typing import Any

import torch

from .consensus import DEFAULT_TRIM, consensus_prediction
from .predictor import Prediction, Predictor
from .uncertainty import medoid_prediction

__all__ = ["WrappingPredictor", "MedoidPredictor", "ConsensusPredictor"]


class WrappingPredictor(Predictor):
    """Base of the wrappers: subclasses set :attr:`method` (the catalog name) and implement
    :meth:`transform`."""

    method = "wrap"

    def __init__(self, inner: Predictor) -> None:
        super().__init__(inner.device)
        self.inner = inner
        self.name = f"{self.method}({inner.name})"
        self.needs_images = inner.needs_images
        self.image_size = inner.image_size
        self.can_record = inner.can_record
        self.reads_files = inner.reads_files
        self.config = {"method": self.method, "inner": dict(inner.config)}

    @property
    def sweepable(self) -> frozenset[str]:  # type: ignore[override]
        """The inner predictor's settings."""
        return self.inner.sweepable

    def with_setting(self, key: str, value: Any) -> Predictor:
        """A copy whose inner predictor has ``key`` set (:meth:`Predictor.with_setting`)."""
        if key not in self.sweepable:
            return super().with_setting(key, value)  # names what it honours
        p = copy.copy(self)
        p.inner = self.inner.with_setting(key, value)
        p.config = dict(self.config) | {"inner": dict(p.inner.config)}
        return p

    def coinciding_draws(self, num_hypotheses: int) -> bool:
        """The inner predictor's, which is asked for the same K."""
        return self.inner.coinciding_draws(num_hypotheses)

    def prepare(self, item: dict[str, Any]) -> dict[str, Any]:
        """The item the inner predictor sees (the item itself unless a subclass changes it)."""
        return item

    def transform(self, pred: Prediction) -> Prediction:
        raise NotImplementedError

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator,
        record: bool = False,
    ) -> Prediction:
        self.check_record(record)
        return self.transform(self.inner.predict(self.prepare(item), num_hypotheses, generator,
                                                 record=record))

    def floor_parts(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator
    ) -> dict[str, Any] | None:
        return self.inner.floor_parts(self.prepare(item), num_hypotheses, generator)


class MedoidPredictor(WrappingPredictor):
    """The K hypotheses with their medoid first
    (:func:`~quacamfm.inference.uncertainty.medoid_prediction`)."""

    method = "medoid"

    def transform(self, pred: Prediction) -> Prediction:
        return medoid_prediction(pred)[0]


class ConsensusPredictor(WrappingPredictor):
    """The consensus of the K hypotheses first
    (:func:`~quacamfm.inference.consensus.consensus_prediction`, inlier factor ``trim``)."""

    method = "consensus"

    def __init__(self, inner: Predictor, trim: float | None = DEFAULT_TRIM) -> None:
        super().__init__(inner)
        self.trim = trim
        self.config = self.config | {"trim": trim}

    def transform(self, pred: Prediction) -> Prediction:
        return consensus_prediction(pred, self.trim)
