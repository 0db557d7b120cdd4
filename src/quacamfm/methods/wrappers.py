"""``medoid:<method>`` and ``consensus:<method>``: the K hypotheses of another method re-ordered
(medoid first) or aggregated (their consensus first; what ``predict`` exports for K > 1)."""

from __future__ import annotations

from quacamfm.inference.wrappers import ConsensusPredictor, MedoidPredictor

from .spec import MethodSpec

__all__ = ["MEDOID", "CONSENSUS"]

MEDOID = MethodSpec(
    name="medoid",
    description="the medoid of another method's K hypotheses (lowest mean relative-rotation "
                "distance to the others; no ground truth)",
    build=lambda ctx: MedoidPredictor(ctx.inner),
    arg="METHOD[:ARG]: the method whose hypotheses it takes",
    wraps=True,
)

CONSENSUS = MethodSpec(
    name="consensus",
    description="the consensus of another method's K hypotheses (aligned onto their medoid, "
                "inliers averaged)",
    build=lambda ctx: ConsensusPredictor(ctx.inner),
    arg="METHOD[:ARG]: the method whose hypotheses it takes",
    wraps=True,
)
