"""Consensus of K hypotheses: frame invariance, noise reduction, outliers, missing cameras."""

from __future__ import annotations

import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.evaluation.metrics import pairwise_errors
from quacamfm.inference.consensus import consensus_pose, consensus_prediction


def _rots(seed, n):
    return torch.tensor(Rotation.random(n, random_state=seed).as_matrix())


def _scene(n=8, seed=0):
    """n cameras on a ring around the origin, looking roughly inwards (cam_from_world)."""
    R = _rots(seed, n)
    ang = torch.arange(n, dtype=torch.float64) * 2 * math.pi / n
    C = torch.stack([3 * torch.cos(ang), 0.5 * torch.sin(3 * ang), 3 * torch.sin(ang)], -1)
    t = -(R @ C[..., None])[..., 0]
    return R, t


def _noisy(R, t, K, rot_deg, trans_sigma, seed):
    """K hypotheses: every camera rotated by its own random rotation of about rot_deg and its
    centre moved by N(0, trans_sigma^2)."""
    g = torch.Generator().manual_seed(seed)
    n = R.shape[0]
    v = torch.randn(K, n, 3, generator=g, dtype=torch.float64)
    v = v / v.norm(dim=-1, keepdim=True) * math.radians(rot_deg)
    E = torch.tensor(Rotation.from_rotvec(v.reshape(-1, 3).numpy()).as_matrix()).reshape(K, n, 3, 3)
    Rk = E @ R
    C = -(R.transpose(-1, -2) @ t[..., None])[..., 0]
    Ck = C + trans_sigma * torch.randn(K, n, 3, generator=g, dtype=torch.float64)
    tk = -(Rk @ Ck[..., None])[..., 0]
    return Rk, tk


def _mean_rot_err(R, t, R_gt, t_gt):
    rot, trans = pairwise_errors(R, t, R_gt, t_gt)
    return float(rot.mean()), float(trans.mean())


def _similarity(R, t, seed):
    """The same cameras in another world frame: X' = s Q X + d (and a camera frame scaled by s)."""
    g = torch.Generator().manual_seed(seed)
    Q = _rots(seed + 100, 1)[0]
    s = 0.5 + 2 * float(torch.rand(1, generator=g))
    d = torch.randn(3, generator=g, dtype=torch.float64)
    R2 = R @ Q.T
    t2 = s * t - (R2 @ d[:, None])[..., 0]
    return R2, t2


def test_identical_hypotheses_give_that_hypothesis():
    R, t = _scene()
    c = consensus_pose(R[None].repeat(4, 1, 1, 1), t[None].repeat(4, 1, 1))
    assert c.medoid == 0 and c.used.all() and c.valid.all()
    assert torch.allclose(c.R_cam_from_world, R, atol=1e-10)
    assert torch.allclose(c.t_cam_from_world, t, atol=1e-10)


def test_single_hypothesis_is_returned():
    R, t = _scene()
    c = consensus_pose(R[None], t[None])
    assert torch.allclose(c.R_cam_from_world, R) and torch.allclose(c.t_cam_from_world, t)


def test_averaging_reduces_sampling_noise():
    R, t = _scene(n=8, seed=1)
    Rk, tk = _noisy(R, t, K=16, rot_deg=10.0, trans_sigma=0.3, seed=2)
    single = [_mean_rot_err(Rk[k], tk[k], R, t) for k in range(16)]
    rot_single = sum(s[0] for s in single) / 16
    trans_single = sum(s[1] for s in single) / 16
    c = consensus_pose(Rk, tk, trim=None)
    rot_c, trans_c = _mean_rot_err(c.R_cam_from_world, c.t_cam_from_world, R, t)
    # 16 independent errors: the mean's error is about a quarter of one sample's
    assert rot_c < 0.5 * rot_single, (rot_c, rot_single)
    assert trans_c < 0.5 * trans_single, (trans_c, trans_single)
    # the medoid alone is no such average
    m = c.medoid
    assert rot_c < _mean_rot_err(Rk[m], tk[m], R, t)[0]


def test_world_frames_and_scales_of_hypotheses_do_not_matter():
    R, t = _scene(n=6, seed=3)
    Rk, tk = _noisy(R, t, K=6, rot_deg=8.0, trans_sigma=0.2, seed=4)
    ref = consensus_pose(Rk, tk)
    moved = [_similarity(Rk[k], tk[k], seed=10 + k) for k in range(6)]
    R2 = torch.stack([m[0] for m in moved])
    t2 = torch.stack([m[1] for m in moved])
    c = consensus_pose(R2, t2)
    assert c.medoid == ref.medoid and torch.equal(c.used, ref.used)
    rot, trans = pairwise_errors(c.R_cam_from_world, c.t_cam_from_world,
                                 ref.R_cam_from_world, ref.t_cam_from_world)
    assert float(rot.max()) < 1e-6 and float(trans.max()) < 1e-5


def test_outlier_hypothesis_is_trimmed():
    R, t = _scene(n=8, seed=5)
    Rk, tk = _noisy(R, t, K=6, rot_deg=4.0, trans_sigma=0.05, seed=6)
    Rk[5] = _rots(77, 8)  # every camera of hypothesis 5 elsewhere
    c = consensus_pose(Rk, tk, trim=1.5)
    assert c.used.tolist() == [True] * 5 + [False]
    all_in = consensus_pose(Rk, tk, trim=None)
    assert all_in.used.all()
    assert _mean_rot_err(c.R_cam_from_world, c.t_cam_from_world, R, t)[0] < \
        _mean_rot_err(all_in.R_cam_from_world, all_in.t_cam_from_world, R, t)[0]


def test_missing_cameras_are_left_out_of_their_mean():
    R, t = _scene(n=5, seed=8)
    Rk, tk = _noisy(R, t, K=4, rot_deg=5.0, trans_sigma=0.1, seed=9)
    valid = torch.ones(4, 5, dtype=torch.bool)
    Rk[0, 2] = float("nan")  # non-finite counts as missing
    valid[1, 2] = False
    Rk[1, 2] = torch.eye(3, dtype=torch.float64) * 7  # garbage behind valid=False is ignored
    valid[:, 4] = False  # camera 4 missing everywhere
    c = consensus_pose(Rk, tk, valid, trim=None)
    assert c.valid.tolist() == [True, True, True, True, False]
    assert torch.isnan(c.R_cam_from_world[4]).all() and torch.isnan(c.t_cam_from_world[4]).all()
    assert torch.isfinite(c.R_cam_from_world[:4]).all()
    Rc = c.R_cam_from_world[:4]
    assert torch.allclose(Rc.transpose(-1, -2) @ Rc, torch.eye(3, dtype=torch.float64), atol=1e-9)
    # camera 2 comes from hypotheses 2 and 3 only: closer to their mean than to hypothesis 0/1
    rot, _ = pairwise_errors(c.R_cam_from_world[:4], c.t_cam_from_world[:4], R[:4], t[:4])
    assert float(rot.max()) < 10.0


def test_bad_input_is_refused():
    R, t = _scene(n=3)
    with pytest.raises(ValueError, match=r"R must have shape \(K, N, 3, 3\)"):
        consensus_pose(R, t)
    with pytest.raises(ValueError, match="t must have shape"):
        consensus_pose(R[None], t)
    with pytest.raises(ValueError, match="valid must have shape"):
        consensus_pose(R[None], t[None], torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="trim must be > 0"):
        consensus_pose(R[None], t[None], trim=0.0)


def test_consensus_prediction_puts_consensus_first_and_keeps_k():
    from quacamfm.inference.predictor import Prediction

    R, t = _scene(n=6, seed=11)
    Rk, tk = _noisy(R, t, K=5, rot_deg=6.0, trans_sigma=0.1, seed=12)
    pred = Prediction(Rk.float(), tk.float(), torch.ones(5, 6, dtype=torch.bool), {"a": 1})
    out = consensus_prediction(pred)
    c = consensus_pose(Rk.float(), tk.float())
    assert out.num_hypotheses == 5 and out.R_cam_from_world.dtype == torch.float32
    assert torch.allclose(out.R_cam_from_world[0], c.R_cam_from_world.float())
    assert torch.equal(out.R_cam_from_world[1], pred.R_cam_from_world[c.medoid])
    assert out.extra["a"] == 1 and out.extra["consensus_medoid_index"] == c.medoid
    single = consensus_prediction(Prediction(Rk[:1], tk[:1], torch.ones(1, 6, dtype=torch.bool)))
    assert torch.equal(single.R_cam_from_world, Rk[:1])


def test_consensus_predictor_on_the_oracle_scores_ground_truth():
    from quacamfm.methods import build_predictor

    R, t = _scene(n=5, seed=13)
    item = {"R_cam_from_world": R.float(), "t_cam_from_world": t.float()}
    pred = build_predictor("consensus:oracle")
    assert pred.config["method"] == "consensus" and pred.config["inner"]["spec"] == "oracle"
    out = pred.predict(item, 4, torch.Generator().manual_seed(0))
    rot, trans = pairwise_errors(out.R_cam_from_world[0], out.t_cam_from_world[0], R, t)
    assert float(rot.max()) < 1e-3 and float(trans.max()) < 1e-2
    with pytest.raises(ValueError, match="consensus:NAME"):
        build_predictor("consensus")
