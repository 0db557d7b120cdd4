"""``ensemble:A+B+...``: the hypotheses of several predictors (e.g. training seeds of one
recipe) as one predictor.

K hypotheses are dealt round-robin over the M members: hypothesis ``j`` is hypothesis ``j // M``
of member ``j % M``, so the first M hypotheses are one from each member and a member is asked
for ``ceil((K - m) / M)`` of them. K must be at least M, so that every member is used (with
``eval`` and ``predict``: ``--hypotheses`` / ``-K``). ``consensus:ensemble:...``
(:class:`~.wrappers.ConsensusPredictor`) aggregates them; the members' predictions may be in
different world frames, which the consensus aligns.

Randomness: every member gets its own generator, seeded by a draw from the caller's, so a run
is reproducible from its seed and members never share a stream.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import torch

from quacamfm.models.base import check_num_hypotheses

from .predictor import Prediction, Predictor

__all__ = ["EnsemblePredictor", "member_counts"]


def member_counts(num_hypotheses: int, num_members: int) -> list[int]:
    """How many of ``num_hypotheses`` each of ``num_members`` members gives (round-robin)."""
    k, m = int(num_hypotheses), int(num_members)
    return [max(0, -(-(k - i) // m)) for i in range(m)]


class EnsemblePredictor(Predictor):
    """The round-robin union of the members' hypotheses (see the module docstring).

    Members must agree on the crop size they expect (the harness crops an item once).
    """

    method = "ensemble"

    def __init__(self, members: Sequence[Predictor], device: str | torch.device = "cpu") -> None:
        members = list(members)
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        sizes = {p.image_size for p in members if p.image_size is not None}
        if len(sizes) > 1:
            listed = ", ".join(f"{p.name}: {p.image_size}" for p in members)
            raise ValueError(f"ensemble members expect different crop sizes ({listed}); "
                             "an ensemble needs one crop size")
        super().__init__(device)
        self.members = members
        self.name = "ensemble(" + "+".join(p.name for p in members) + ")"
        self.needs_images = any(p.needs_images for p in members)
        self.image_size = next(iter(sizes), None)
        self.can_record = False
        self.reads_files = any(p.reads_files for p in members)
        self.config = {"method": self.method, "members": [dict(p.config) for p in members]}

    @property
    def sweepable(self) -> frozenset[str]:  # type: ignore[override]
        """The settings every member honours."""
        return frozenset.intersection(*(m.sweepable for m in self.members))

    def with_setting(self, key: str, value: Any) -> Predictor:
        """A copy whose members all have ``key`` set (:meth:`Predictor.with_setting`)."""
        if key not in self.sweepable:
            return super().with_setting(key, value)  # names what it honours
        p = copy.copy(self)
        p.members = [m.with_setting(key, value) for m in self.members]
        p.config = dict(self.config) | {"members": [dict(m.config) for m in p.members]}
        return p

    def coinciding_draws(self, num_hypotheses: int) -> bool:
        """Whether any member's share of the K hypotheses (:func:`member_counts`) coincides."""
        counts = member_counts(num_hypotheses, len(self.members))
        return any(m.coinciding_draws(c) for m, c in zip(self.members, counts))

    def predict(
        self, item: dict[str, Any], num_hypotheses: int, generator: torch.Generator,
        record: bool = False,
    ) -> Prediction:
        k = check_num_hypotheses(num_hypotheses)
        self.check_record(record)
        if k < len(self.members):
            raise ValueError(f"{self.name}: {k} hypotheses for {len(self.members)} members would "
                             f"leave members out; ask for at least {len(self.members)} (e.g. "
                             f"--hypotheses {len(self.members)})")
        counts = member_counts(k, len(self.members))
        # one seed per member, all drawn first, so member m's stream does not depend on K
        seeds = torch.randint(0, 2**62, (len(self.members),), generator=generator).tolist()
        preds: list[Prediction] = []
        for member, count, seed in zip(self.members, counts, seeds):  # every count >= 1
            p = member.predict(item, count, torch.Generator().manual_seed(int(seed)))
            if p.num_hypotheses != count:
                raise ValueError(f"ensemble member {member.name!r} gave {p.num_hypotheses} "
                                 f"hypotheses, asked for {count}")
            preds.append(p)
        order = [(j % len(self.members), j // len(self.members)) for j in range(k)]
        R = torch.stack([preds[m].R_cam_from_world[i] for m, i in order])
        t = torch.stack([preds[m].t_cam_from_world[i] for m, i in order])
        valid = torch.stack([preds[m].valid[i] for m, i in order])
        extra: dict[str, Any] = {"members_used": len(preds)}
        for key in ("time_backbone_s", "time_flow_s", "time_total_s"):
            if all(key in p.extra for p in preds):
                extra[key] = float(sum(p.extra[key] for p in preds))
        return Prediction(R, t, valid, extra)
