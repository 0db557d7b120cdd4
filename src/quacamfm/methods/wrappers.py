"""``medoid:<method>`` and ``consensus:<method>``: the K hypotheses of another method re-ordered
(medoid first) or aggregated (their consensus first; what ``predict`` exports for K > 1); and
``ensemble:<method>+<method>+...``: the hypotheses of several methods dealt round-robin (e.g.
``consensus:ensemble:quacamfm:RUN_A+quacamfm:RUN_B``); and ``mirrored:<method>``: another method
on the mirror images, its poses mirrored back; and ``rereferenced:<method>``: another method
with frame N // 2 as the reference frame, its cameras put back in order."""

from __future__ import annotations

from quacamfm.inference.ensemble import EnsemblePredictor
from quacamfm.inference.mirrored import MirroredPredictor
from quacamfm.inference.rereferenced import RereferencedPredictor
from quacamfm.inference.wrappers import ConsensusPredictor, MedoidPredictor

from .spec import MethodSpec

__all__ = ["MEDOID", "CONSENSUS", "ENSEMBLE", "MIRRORED", "REREFERENCED"]

MEDOID = MethodSpec(
    name="medoid",
    description="the medoid of another method's K hypotheses (lowest mean relative-rotation "
                "distance to the others; no ground truth)",
    build=lambda ctx: MedoidPredictor(ctx.inner),
    arg="METHOD[:ARG]: the method whose hypotheses it takes",
    wraps=True,
    aggregates=True,
)

CONSENSUS = MethodSpec(
    name="consensus",
    description="the consensus of another method's K hypotheses (aligned onto their medoid, "
                "inliers averaged)",
    build=lambda ctx: ConsensusPredictor(ctx.inner),
    arg="METHOD[:ARG]: the method whose hypotheses it takes",
    wraps=True,
    aggregates=True,
)

ENSEMBLE = MethodSpec(
    name="ensemble",
    description="several methods as one: K hypotheses dealt round-robin over them (the first "
                "from the first method); wrap it in consensus: to aggregate them",
    build=lambda ctx: EnsemblePredictor(ctx.members, device=ctx.device),
    arg="METHOD[:ARG]+METHOD[:ARG]+...: two or more method specs joined by +",
    joins=True,
)

MIRRORED = MethodSpec(
    name="mirrored",
    description="another method on the left-right mirror images of the crops, its poses "
                "mirrored back (x -> -x); for methods that read only the crops",
    build=lambda ctx: MirroredPredictor(ctx.inner),
    arg="METHOD[:ARG]: the method it runs on the mirror images",
    wraps=True,
)

REREFERENCED = MethodSpec(
    name="rereferenced",
    description="another method with frame N // 2 as the reference frame (swapped with frame "
                "0), its cameras put back in order and in camera 0's frame",
    build=lambda ctx: RereferencedPredictor(ctx.inner),
    arg="METHOD[:ARG]: the method it runs with the other reference frame",
    wraps=True,
)
