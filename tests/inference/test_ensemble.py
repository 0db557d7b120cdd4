"""``ensemble:A+B+...``: hypotheses dealt round-robin over the members, each member seeded from
the caller's generator, and its consensus."""

from __future__ import annotations

import pytest
import torch

from quacamfm.evaluation.metrics import pairwise_errors
from quacamfm.inference.ensemble import EnsemblePredictor, member_counts
from quacamfm.inference.predictor import Prediction, Predictor
from quacamfm.methods import build_predictor, spec_checkpoints
from quacamfm.methods.reference import OraclePredictor, RandomPredictor, StaticPredictor


class _Tagged(Predictor):
    """Hypothesis i of member ``tag``: translation (tag, i, seed draw) for every camera."""

    def __init__(self, tag: int, image_size: int | None = None) -> None:
        super().__init__()
        self.tag, self.image_size, self.name = tag, image_size, f"m{tag}"
        self.asked: list[int] = []

    def predict(self, item, num_hypotheses, generator, record=False):
        self.asked.append(num_hypotheses)
        n = item["n"]
        draw = torch.rand((), generator=generator)
        t = torch.stack([torch.tensor([self.tag, i, float(draw)]) for i in range(num_hypotheses)])
        t = t[:, None].expand(num_hypotheses, n, 3).contiguous()
        R = torch.eye(3).expand(num_hypotheses, n, 3, 3).contiguous()
        return Prediction(R, t, torch.ones(num_hypotheses, n, dtype=torch.bool),
                          {"time_total_s": 1.0})


def test_member_counts_deal_round_robin():
    assert member_counts(1, 3) == [1, 0, 0]
    assert member_counts(3, 3) == [1, 1, 1]
    assert member_counts(7, 3) == [3, 2, 2]
    assert sum(member_counts(11, 4)) == 11


def test_hypotheses_interleave_members_and_seeds_come_from_the_caller():
    members = [_Tagged(0), _Tagged(1), _Tagged(2)]
    ens = EnsemblePredictor(members)
    out = ens.predict({"n": 4}, 7, torch.Generator().manual_seed(5))
    assert out.num_hypotheses == 7 and out.R_cam_from_world.shape == (7, 4, 3, 3)
    tags = out.t_cam_from_world[:, 0, 0].tolist()
    index = out.t_cam_from_world[:, 0, 1].tolist()
    assert tags == [0, 1, 2, 0, 1, 2, 0] and index == [0, 0, 0, 1, 1, 1, 2]
    assert [m.asked for m in members] == [[3], [2], [2]]
    assert out.extra["time_total_s"] == 3.0 and out.extra["members_used"] == 3
    # the members draw from different streams, and the same caller seed repeats them all
    draws = out.t_cam_from_world[:3, 0, 2]
    assert len(set(draws.tolist())) == 3
    again = EnsemblePredictor(members).predict({"n": 4}, 7, torch.Generator().manual_seed(5))
    assert torch.equal(again.t_cam_from_world, out.t_cam_from_world)
    other = EnsemblePredictor(members).predict({"n": 4}, 7, torch.Generator().manual_seed(6))
    assert not torch.equal(other.t_cam_from_world, out.t_cam_from_world)
    # a member's seed does not depend on K
    three = EnsemblePredictor(members).predict({"n": 4}, 3, torch.Generator().manual_seed(5))
    assert torch.equal(three.t_cam_from_world[:, 0, 2], draws)
    assert [m.asked[-1] for m in members] == [1, 1, 1]
    with pytest.raises(ValueError, match="2 hypotheses for 3 members.*--hypotheses 3"):
        ens.predict({"n": 4}, 2, torch.Generator().manual_seed(5))


def test_bad_ensembles_are_refused():
    with pytest.raises(ValueError, match="at least 2 members"):
        EnsemblePredictor([_Tagged(0)])
    with pytest.raises(ValueError, match="m0: 160, m1: 224"):
        EnsemblePredictor([_Tagged(0, 160), _Tagged(1, 224)])
    with pytest.raises(ValueError, match="record"):
        EnsemblePredictor([_Tagged(0), _Tagged(1)]).predict(
            {"n": 2}, 2, torch.Generator().manual_seed(0), record=True)


def test_catalog_builds_members_and_their_consensus():
    from quacamfm.methods import parse_method_spec

    p = build_predictor("E=consensus:ensemble:oracle+random+static")
    assert p.name == "E" and p.config["inner"]["method"] == "ensemble"
    # default labels name every member, so two ensembles of one last member differ
    assert parse_method_spec("ensemble:quacamfm:runs/a+quacamfm:runs/c")[0] == (
        "ensemble:quacamfm:a+quacamfm:c")
    assert parse_method_spec("consensus:ensemble:quacamfm:runs/b+mirrored:quacamfm:runs/c")[0] \
        == "consensus:ensemble:quacamfm:b+mirrored:c"
    assert parse_method_spec("consensus:quacamfm:runs/a")[0] == "consensus:a"
    ens = p.inner
    assert isinstance(ens, EnsemblePredictor)
    assert [type(m) for m in ens.members] == [OraclePredictor, RandomPredictor, StaticPredictor]
    assert spec_checkpoints("ensemble:quacamfm:runs/a+consensus:quacamfm:runs/b") == [
        "runs/a", "runs/b"]
    for bad in ("ensemble", "ensemble:oracle", "ensemble:oracle+", "ensemble:+random"):
        with pytest.raises(ValueError, match=r"joins two or more method specs"):
            build_predictor(bad)
    with pytest.raises(FileNotFoundError, match="/no/such/run"):
        build_predictor("ensemble:oracle+quacamfm:/no/such/run")


def test_consensus_of_oracle_members_is_the_ground_truth():
    g = torch.Generator().manual_seed(3)
    R = torch.linalg.qr(torch.randn(5, 3, 3, generator=g))[0]
    R = R * torch.linalg.det(R)[:, None, None]
    t = torch.randn(5, 3, generator=g)
    item = {"R_cam_from_world": R, "t_cam_from_world": t}
    pred = build_predictor("ensemble:oracle+mirrored:oracle")
    out = pred.predict(item, 4, torch.Generator().manual_seed(0))
    assert out.extra["members_used"] == 2
    for j in range(4):  # both members, in turn, give the ground truth
        rot, trans = pairwise_errors(out.R_cam_from_world[j], out.t_cam_from_world[j], R, t)
        assert float(rot.max()) < 1e-3 and float(trans.max()) < 1e-2
    out = build_predictor("consensus:ensemble:oracle+mirrored:oracle").predict(
        item, 4, torch.Generator().manual_seed(0))
    rot, trans = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0], R, t)
    assert float(rot.max()) < 1e-3 and float(trans.max()) < 1e-2


# ---------------------------------------------------------------- mirrored:
class _FromImages(Predictor):
    """A deterministic function of the crops: camera i rotated about its y axis by the mean
    column position ``a`` of its image's brightness and placed at ``(a, y, 2)``. With
    ``y = 1`` it is mirror-equivariant (a flip negates ``a``); with ``y = a`` it is not."""

    needs_images = True

    def __init__(self, equivariant: bool) -> None:
        super().__init__()
        self.equivariant = equivariant

    def predict(self, item, num_hypotheses, generator, record=False):
        images = item["images"]
        w = images.shape[-1]
        cols = torch.arange(w, dtype=torch.float32) - (w - 1) / 2
        mass = images.mean(dim=(1, 2))  # (N, W)
        a = (mass * cols).sum(-1) / mass.sum(-1)  # (N,)
        c, s, z, o = torch.cos(a), torch.sin(a), torch.zeros_like(a), torch.ones_like(a)
        R = torch.stack([torch.stack([c, z, s], -1), torch.stack([z, o, z], -1),
                         torch.stack([-s, z, c], -1)], -2)
        t = torch.stack([a, o if self.equivariant else a, 2 * o], -1)
        k = num_hypotheses
        return Prediction(R.expand(k, -1, -1, -1), t.expand(k, -1, -1),
                          torch.ones(k, len(a), dtype=torch.bool))


def test_mirrored_oracle_gives_the_ground_truth_and_leaves_the_item_alone():
    from quacamfm.inference.mirrored import mirror_item

    g = torch.Generator().manual_seed(4)
    R = torch.linalg.qr(torch.randn(4, 3, 3, generator=g, dtype=torch.float64))[0]
    R = (R * torch.linalg.det(R)[:, None, None]).float()
    t = torch.randn(4, 3, generator=g)
    # a non-square crop (H 6, W 8), so a mixed-up H and W shows
    item = {"R_cam_from_world": R, "t_cam_from_world": t, "images": torch.rand(4, 3, 6, 8),
            "principal_px": torch.tensor([[3.0, 4.0]] * 4),
            "image_hw": torch.tensor([[6.0, 8.0]] * 4), "paths": ["a.jpg"] * 4}
    before = {k: v.clone() for k, v in item.items() if torch.is_tensor(v)}
    out = build_predictor("mirrored:oracle").predict(item, 2, torch.Generator().manual_seed(0))
    rot, trans = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0], R, t)
    assert float(rot.max()) < 1e-3 and float(trans.max()) < 1e-2
    for k, v in before.items():  # the caller's item is untouched
        assert torch.equal(item[k], v)
    m = mirror_item(item)
    assert "paths" not in m and torch.equal(m["images"], item["images"].flip(-1))
    assert m["principal_px"][0].tolist() == [5.0, 4.0]
    assert torch.allclose(m["R_cam_from_world"][0], item["R_cam_from_world"][0]
                          * torch.tensor([[1, -1, -1], [-1, 1, 1], [-1, 1, 1]]))


def test_mirrored_equivariant_method_is_the_method():
    from quacamfm.inference.mirrored import MirroredPredictor

    item = {"images": torch.rand(3, 3, 10, 10, generator=torch.Generator().manual_seed(1))}
    for equivariant in (True, False):
        base = _FromImages(equivariant).predict(item, 1, torch.Generator())
        via = MirroredPredictor(_FromImages(equivariant)).predict(item, 1, torch.Generator())
        same = (torch.allclose(via.R_cam_from_world, base.R_cam_from_world, atol=1e-6)
                and torch.allclose(via.t_cam_from_world, base.t_cam_from_world, atol=1e-6))
        assert same == equivariant
        assert torch.allclose(via.R_cam_from_world, base.R_cam_from_world, atol=1e-6)


def test_mirrored_refuses_methods_that_read_the_files(tmp_path):
    from quacamfm.inference.mirrored import MirroredPredictor

    class _Files(_Tagged):
        reads_files = True

    with pytest.raises(ValueError, match="mirrored: 'm0' reads the original image files"):
        MirroredPredictor(_Files(0))
    # through wrappers and ensembles too
    from quacamfm.inference.wrappers import ConsensusPredictor

    with pytest.raises(ValueError, match="reads the original image files"):
        MirroredPredictor(ConsensusPredictor(EnsemblePredictor([_Tagged(1), _Files(0)])))
    with pytest.raises(ValueError, match="reads the original image files"):
        build_predictor("mirrored:colmap")


def test_predict_aggregates_ensembles_and_records_their_checkpoints():
    from quacamfm.app.predict import _aggregated, _checkpoints

    assert not _aggregated("ensemble", "oracle+random")
    assert not _aggregated("mirrored", "quacamfm:runs/a")
    assert _aggregated("mirrored", "consensus:quacamfm:runs/a")
    assert _aggregated("consensus", "quacamfm:runs/a") and _aggregated("static", None)

    class _Ck(_Tagged):
        def __init__(self, tag):
            super().__init__(tag)
            self.config = {"checkpoint": f"run{tag}.pt"}

    from quacamfm.inference.mirrored import MirroredPredictor
    from quacamfm.inference.wrappers import ConsensusPredictor

    p = ConsensusPredictor(EnsemblePredictor([_Ck(0), MirroredPredictor(_Ck(0)), _Ck(1)]))
    assert _checkpoints(p) == ["run0.pt", "run1.pt"]


def test_coinciding_draws_follow_the_flow_members_share_of_k(tmp_path):
    """Draws coincide only where a flow model at prior scale 0 is asked for more than one of
    them: a member of an ensemble gets its round-robin share of K; a wrapper passes K on."""
    from tiny_run import untrained_run

    ckpt = untrained_run(tmp_path / "run")
    flow = build_predictor(f"quacamfm:{ckpt}", prior_scale=0.0)
    assert flow.coinciding_draws(2) and not flow.coinciding_draws(1)
    assert not build_predictor(f"quacamfm:{ckpt}").coinciding_draws(8)  # scale 1: distinct
    assert not build_predictor(f"quacamfm:{ckpt}", prior_scale=0.5).coinciding_draws(8)
    assert build_predictor(f"consensus:quacamfm:{ckpt}", prior_scale=0.0).coinciding_draws(2)
    pair = build_predictor(f"ensemble:quacamfm:{ckpt}+mirrored:quacamfm:{ckpt}", prior_scale=0.0)
    assert not pair.coinciding_draws(2)  # one draw per member: two different models
    assert pair.coinciding_draws(3)  # the first member draws twice
    assert not EnsemblePredictor([_Tagged(0), _Tagged(1)]).coinciding_draws(6)  # no prior
    assert not StaticPredictor().coinciding_draws(4)
