"""``rereferenced:<method>``: the inner method sees frame N // 2 first; its cameras come back in
the item's order, in camera 0's frame."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from quacamfm.evaluation.metrics import pairwise_errors
from quacamfm.geometry.canonical import to_reference_frame
from quacamfm.inference.predictor import Prediction, Predictor
from quacamfm.inference.rereferenced import (
    RereferencedPredictor,
    reference_index,
    swap_frames,
)
from quacamfm.methods import build_predictor


def _poses(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    R = torch.linalg.qr(torch.randn(n, 3, 3, generator=g, dtype=torch.float64))[0]
    R = R * torch.linalg.det(R)[:, None, None]
    return R.float(), torch.randn(n, 3, generator=g)


class _PerFrame(Predictor):
    """Camera i's pose is a fixed function of its own crop (its mean brightness ``a``): rotation
    by ``a`` about y, centre ``(a, 2a, 1)``, in one world frame; so the cameras' relative poses do
    not depend on the order of the frames. Remembers the items it was given."""

    needs_images = True

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[dict] = []

    def predict(self, item, num_hypotheses, generator, record=False):
        self.seen.append(item)
        a = item["images"].mean(dim=(1, 2, 3)) * 3
        c, s, z, o = torch.cos(a), torch.sin(a), torch.zeros_like(a), torch.ones_like(a)
        R = torch.stack([torch.stack([c, z, s], -1), torch.stack([z, o, z], -1),
                         torch.stack([-s, z, c], -1)], -2)
        C = torch.stack([a, 2 * a, o], -1)
        t = -(R @ C[..., None])[..., 0]
        k = num_hypotheses
        valid = torch.ones(k, len(a), dtype=torch.bool)
        return Prediction(R.expand(k, -1, -1, -1).clone(), t.expand(k, -1, -1).clone(), valid)


def test_reference_index_and_swap_frames():
    assert [reference_index(n) for n in (1, 2, 3, 10, 11)] == [0, 1, 1, 5, 5]
    R, t = _poses(4, 0)
    item = {"R_cam_from_world": R, "t_cam_from_world": t, "images": torch.rand(4, 3, 5, 5),
            "frame_keys": ["a", "b", "c", "d"], "paths": ("pa", "pb", "pc", "pd"),
            "scale": torch.tensor(2.0), "sequence": "s1", "image_hw": torch.ones(4, 2),
            "frame_numbers": np.array([10, 11, 12, 13])}
    before = {k: v.clone() for k, v in item.items() if torch.is_tensor(v)}
    out = swap_frames(item, 2)
    assert out["frame_keys"] == ["c", "b", "a", "d"]
    assert out["paths"] == ("pc", "pb", "pa", "pd")
    assert out["frame_numbers"].tolist() == [12, 11, 10, 13]
    assert item["frame_numbers"].tolist() == [10, 11, 12, 13]
    assert torch.equal(out["images"][0], item["images"][2])
    assert torch.equal(out["images"][2], item["images"][0])
    assert torch.equal(out["images"][1], item["images"][1])
    assert torch.equal(out["R_cam_from_world"][[2, 1, 0, 3]], item["R_cam_from_world"])
    assert out["sequence"] == "s1" and torch.equal(out["scale"], item["scale"])
    for k, v in before.items():  # the caller's item is untouched
        assert torch.equal(item[k], v)
    assert item["frame_keys"] == ["a", "b", "c", "d"]
    with pytest.raises(ValueError, match="frame 4 is not one of the item's 4 frames"):
        swap_frames(item, 4)


def test_rereferenced_oracle_gives_the_ground_truth_in_camera_0s_frame():
    R, t = _poses(5, 1)
    item = {"R_cam_from_world": R, "t_cam_from_world": t}
    out = build_predictor("rereferenced:oracle").predict(item, 2, torch.Generator().manual_seed(0))
    assert out.R_cam_from_world.shape == (2, 5, 3, 3) and out.valid.all()
    rot, trans = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0], R, t)
    assert float(rot.max()) < 1e-3 and float(trans.max()) < 1e-2
    R_ref, t_ref = to_reference_frame(R, t, ref=0)  # camera 0 at the identity, as the flow's
    assert torch.allclose(out.R_cam_from_world[0], R_ref, atol=1e-5)
    assert torch.allclose(out.t_cam_from_world[0], t_ref, atol=1e-5)


def test_inner_sees_frame_n_over_2_first_and_cameras_come_back_in_order():
    images = torch.rand(6, 3, 4, 4, generator=torch.Generator().manual_seed(2))
    item = {"images": images}
    inner = _PerFrame()
    base = inner.predict(item, 1, torch.Generator())
    out = RereferencedPredictor(inner).predict(item, 3, torch.Generator())
    assert torch.equal(inner.seen[-1]["images"][0], images[3])  # N // 2 = 3 went first
    assert torch.equal(inner.seen[-1]["images"][3], images[0])
    # the same cameras, in the item's order (only the world frame differs)
    rot, trans = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0],
                                 base.R_cam_from_world[0], base.t_cam_from_world[0])
    assert float(rot.max()) < 1e-3 and float(trans.max()) < 1e-2
    eye = torch.eye(3).expand(3, 3, 3)
    assert torch.allclose(out.R_cam_from_world[:, 0], eye, atol=1e-5)
    assert torch.allclose(out.t_cam_from_world[:, 0], torch.zeros(3, 3), atol=1e-5)
    # a swap that is not undone would put camera 3's pose at camera 0
    wrong = base.R_cam_from_world[0][[3, 1, 2, 0, 4, 5]]
    rot_w, _ = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0], wrong,
                               base.t_cam_from_world[0][[3, 1, 2, 0, 4, 5]])
    assert float(rot_w.max()) > 1.0


def test_a_hypothesis_without_camera_0_keeps_the_inner_frame():
    R, t = _poses(4, 3)

    class _Holes(Predictor):
        def predict(self, item, num_hypotheses, generator, record=False):
            valid = torch.ones(2, 4, dtype=torch.bool)
            valid[0, 2] = False  # frame 2 of the swapped item is camera 0 of the original
            return Prediction(R.expand(2, -1, -1, -1).clone(), t.expand(2, -1, -1).clone(),
                              valid)

    out = RereferencedPredictor(_Holes()).predict({"R_cam_from_world": R}, 2, torch.Generator())
    assert out.valid[0].tolist() == [False, True, True, True] and out.valid[1].all()
    swapped = [2, 1, 0, 3]
    assert torch.equal(out.R_cam_from_world[0], R[swapped])  # left as the inner gave it
    R_ref, _ = to_reference_frame(R[swapped], t[swapped], ref=0)
    assert torch.allclose(out.R_cam_from_world[1], R_ref, atol=1e-6)


def test_rereferenced_flow_in_a_consensus_runs_end_to_end(tmp_path):
    from tiny_run import untrained_run

    run = untrained_run(tmp_path / "run")
    pred = build_predictor(f"consensus:ensemble:quacamfm:{run}+rereferenced:quacamfm:{run}")
    item = {"images": torch.rand(5, 3, 32, 32, generator=torch.Generator().manual_seed(4))}
    out = pred.predict(item, 4, torch.Generator().manual_seed(0))
    assert out.R_cam_from_world.shape == (4, 5, 3, 3)
    assert torch.isfinite(out.R_cam_from_world).all() and torch.isfinite(out.t_cam_from_world).all()
    single = build_predictor(f"rereferenced:quacamfm:{run}")
    a = single.predict(item, 2, torch.Generator().manual_seed(1))
    b = single.predict(item, 2, torch.Generator().manual_seed(1))
    assert torch.equal(a.R_cam_from_world, b.R_cam_from_world)  # seeded by the caller
    flow = build_predictor(f"quacamfm:{run}").predict(item, 2, torch.Generator().manual_seed(1))
    assert not torch.allclose(a.R_cam_from_world, flow.R_cam_from_world)  # another input


def test_per_camera_extras_come_back_in_order_and_the_rest_is_left_alone():
    images = torch.rand(5, 3, 4, 4, generator=torch.Generator().manual_seed(5))

    class _Facts(_PerFrame):
        def predict(self, item, num_hypotheses, generator, record=False):
            p = super().predict(item, num_hypotheses, generator, record)
            brightness = item["images"].mean(dim=(1, 2, 3)).tolist()
            p.extra = {"spread_deg": brightness, "cameras_info": [{"b": b} for b in brightness],
                       "consensus_used": [True, False, True, True, True], "time_total_s": 1.0}
            return p

    out = RereferencedPredictor(_Facts()).predict({"images": images}, 1, torch.Generator())
    want = images.mean(dim=(1, 2, 3)).tolist()
    assert out.extra["spread_deg"] == want  # camera i's value is camera i's again
    assert [c["b"] for c in out.extra["cameras_info"]] == want
    # a per-hypothesis list of length N (K = N here) is not mistaken for a per-camera one
    assert out.extra["consensus_used"] == [True, False, True, True, True]
    assert out.extra["time_total_s"] == 1.0
