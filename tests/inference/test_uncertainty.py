"""Uncertainty from K hypotheses: spread and medoid on hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.inference.uncertainty import (
    hypothesis_distances,
    hypothesis_uncertainty,
    medoid_prediction,
    per_camera_rotation_error,
)


def _rots(seed, n):
    return torch.tensor(Rotation.random(n, random_state=seed).as_matrix())


def _rz(deg):
    return torch.tensor(Rotation.from_euler("z", deg, degrees=True).as_matrix())


def test_identical_hypotheses_have_zero_spread():
    R = _rots(0, 5)[None].repeat(4, 1, 1, 1)
    m, s = hypothesis_uncertainty(R, torch.zeros(4, 5, 3))
    assert m == 0
    assert s.shape == (5,)
    assert torch.allclose(s, torch.zeros(5, dtype=torch.float64), atol=1e-5)


def test_world_frame_change_does_not_count_as_spread():
    R = _rots(1, 4)
    G = _rots(2, 3)
    # each hypothesis in another world frame: R_i G_k^T (same relative rotations)
    Rk = torch.stack([R @ G[k].T for k in range(3)])
    _, s = hypothesis_uncertainty(Rk)
    assert float(s.max()) < 1e-5


def test_perturbed_camera_has_largest_spread_and_hand_values():
    N, K = 4, 3
    R = _rots(3, N)[None].repeat(K, 1, 1, 1).clone()
    R[2, 1] = _rz(30.0) @ R[2, 1]  # camera 1 wrong in hypothesis 2 by 30 degrees
    m, s = hypothesis_uncertainty(R)
    assert m in (0, 1)  # both unperturbed hypotheses are medoids; the first one wins
    assert m == 0
    assert int(torch.argmax(s)) == 1
    # hand values: camera 1 differs by 30 deg from the medoid on its 3 pairs in hypothesis 2,
    # 0 in hypothesis 1 -> mean over the 2 other hypotheses = 15; camera j != 1 has 1 of 3
    # pairs off by 30 in one hypothesis -> 30 / 3 / 2 = 5
    assert np.allclose(s.numpy(), [5.0, 15.0, 5.0, 5.0], atol=1e-6)
    D = hypothesis_distances(R)
    # 3 of the 6 pairs involve camera 1
    assert np.allclose(D.numpy(), [[0, 0, 15], [0, 0, 15], [15, 15, 0]], atol=1e-6)


def test_medoid_on_hand_built_case():
    # hypotheses: camera 1 rotated about z by 0, 10, 15, 16, 40 degrees relative to camera 0;
    # one pair, so D(k, l) = |a_k - a_l| and the sums are 81, 51, 46, 47, 119 -> medoid 2
    angles = [0.0, 10.0, 15.0, 16.0, 40.0]
    R0 = _rots(5, 1)[0]
    R = torch.stack([torch.stack([R0, _rz(a) @ R0]) for a in angles])
    m, s = hypothesis_uncertainty(R)
    assert m == 2
    # spread: mean |a_k - 15| over k != 2 = (15 + 5 + 1 + 25) / 4 = 11.5, for both cameras
    assert np.allclose(s.numpy(), [11.5, 11.5], atol=1e-6)


def test_single_hypothesis_and_bad_shapes():
    m, s = hypothesis_uncertainty(_rots(6, 3)[None])
    assert m == 0 and torch.equal(s, torch.zeros(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="R must have shape"):
        hypothesis_uncertainty(torch.zeros(3, 3, 3))
    with pytest.raises(ValueError, match="t must have shape"):
        hypothesis_uncertainty(_rots(6, 3)[None], torch.zeros(1, 2, 3))


def test_per_camera_error_and_medoid_prediction_reorders():
    from quacamfm.inference.predictor import Prediction

    R_gt = _rots(7, 3)
    R_bad = R_gt.clone()
    R_bad[2] = _rz(20.0) @ R_bad[2]
    err = per_camera_rotation_error(R_bad, R_gt)
    assert np.allclose(err.numpy(), [10.0, 10.0, 20.0], atol=1e-6)
    Rk = torch.stack([R_bad, R_gt, R_gt]).float()
    pred = Prediction(Rk, torch.zeros(3, 3, 3), torch.ones(3, 3, dtype=torch.bool))
    out, spread = medoid_prediction(pred)
    assert out.extra["medoid_index"] == 1
    assert torch.equal(out.R_cam_from_world[0], Rk[1])
    assert torch.equal(out.R_cam_from_world[1], Rk[0])  # others keep their order
    assert torch.equal(out.R_cam_from_world[2], Rk[2])
    assert int(torch.argmax(spread)) == 2


def test_medoid_predictor_wraps_another_method():
    from quacamfm.methods import build_predictor

    R = _rots(21, 4)
    t = torch.randn(4, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    item = {"R_cam_from_world": R.float(), "t_cam_from_world": t.float()}
    pred = build_predictor("medoid:random")
    assert pred.config["method"] == "medoid" and pred.config["inner"]["spec"] == "random"
    g = torch.Generator().manual_seed(3)
    out = pred.predict(item, 5, g)
    raw = build_predictor("random").predict(item, 5, torch.Generator().manual_seed(3))
    m = out.extra["medoid_index"]
    assert out.num_hypotheses == 5
    assert torch.equal(out.R_cam_from_world[0], raw.R_cam_from_world[m])  # medoid first
    assert m == hypothesis_uncertainty(raw.R_cam_from_world, None)[0]
    with pytest.raises(ValueError, match="medoid:NAME"):
        build_predictor("medoid")
