"""Evaluation metrics of both protocols, against hand-computed values and scipy / numpy."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.evaluation import metrics as M
from quacamfm.evaluation.protocols import Protocol, aggregate, evaluate_sample, get_protocol
from quacamfm.geometry.cameras import Cameras


def _random_poses(n, seed, spread=3.0):
    rng = np.random.default_rng(seed)
    R = Rotation.random(n, random_state=rng).as_matrix()
    C = rng.normal(size=(n, 3)) * spread
    t = -np.einsum("nij,nj->ni", R, C)
    return torch.tensor(R), torch.tensor(t)


def _rz(deg):
    return torch.tensor(Rotation.from_euler("z", deg, degrees=True).as_matrix())


def _world_similarity(R, t, s, Q, b):
    """Poses of the same cameras in the world y = s Q x + b (cameras' own frames scaled by s)."""
    R2 = R @ Q.T
    t2 = s * t - (R2 @ b)
    return R2, t2


def test_identical_poses_are_perfect():
    R, t = _random_poses(6, 0)
    rot, trans = M.pairwise_errors(R, t, R, t)
    assert rot.shape == trans.shape == (15,)
    assert rot.max() < 1e-6 and trans.max() < 1e-6
    table = M.summarize([{"rot_err_deg": rot, "trans_err_deg": trans}])
    assert all(v == pytest.approx(100.0) for v in table["mean"].values())
    c = M.camera_centre_errors(R, t, R, t)
    assert c.max() < 1e-9


def test_global_similarity_is_invisible():
    R, t = _random_poses(7, 1)
    Q = torch.tensor(Rotation.from_rotvec([0.3, -1.2, 2.0]).as_matrix())
    R2, t2 = _world_similarity(R, t, 3.7, Q, torch.tensor([5.0, -2.0, 11.0], dtype=torch.float64))
    # the similarity really changed the absolute poses
    assert (R2 - R).abs().max() > 0.1 and (t2 - t).abs().max() > 1.0
    rot, trans = M.pairwise_errors(R2, t2, R, t)
    assert rot.max() < 1e-6 and trans.max() < 1e-6
    table = M.summarize([{"rot_err_deg": rot, "trans_err_deg": trans}])
    assert table["mean"]["AUC@30"] == pytest.approx(100.0)
    rp = aggregate("relpose", [evaluate_sample("relpose", (R2, t2), (R, t))])
    assert rp["mean"]["RotAcc@15"] == pytest.approx(100.0)
    assert rp["mean"]["CamCentreAcc@0.1"] == pytest.approx(100.0)


def test_camera_on_axis_rotated_10_degrees_hand_computed():
    # three cameras with R = I on the optical (z) axis; camera 1 spins 10 deg about its axis
    R = torch.eye(3, dtype=torch.float64).repeat(3, 1, 1)
    C = torch.tensor([[0.0, 0, 0], [0, 0, 1], [0, 0, 3]], dtype=torch.float64)
    t = -C
    Rp, tp = R.clone(), t.clone()
    Rp[1] = _rz(10.0)
    tp[1] = -(Rp[1] @ C[1])  # the centre stays where it is
    rot, trans = M.pairwise_errors(Rp, tp, R, t)
    # pair order (0,1), (0,2), (1,2)
    assert rot.tolist() == pytest.approx([10.0, 0.0, 10.0], abs=1e-9)
    assert trans.tolist() == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    table = M.summarize([{"rot_err_deg": rot, "trans_err_deg": trans}])["mean"]
    assert table["RRA@5"] == pytest.approx(100 / 3)
    assert table["RRA@15"] == pytest.approx(100.0)
    assert table["RTA@5"] == pytest.approx(100.0)
    # AUC: exactly 10 deg sits on a bin edge, where rounding (9.999999999999998) decides the
    # side, so spin by 10.5 deg: e = (10.5, 0, 10.5), P(e < k) = 1/3 for k = 1..10 and 1 for
    # k = 11..30, AUC = 100 (10 / 3 + 20) / 30 = 77.78
    Rp[1] = _rz(10.5)
    tp[1] = -(Rp[1] @ C[1])
    rot, trans = M.pairwise_errors(Rp, tp, R, t)
    assert rot.tolist() == pytest.approx([10.5, 0.0, 10.5], abs=1e-9)
    table = M.summarize([{"rot_err_deg": rot, "trans_err_deg": trans}])["mean"]
    assert table["AUC@30"] == pytest.approx(100 * (10 / 3 + 20) / 30)
    assert table["RRA@5"] == pytest.approx(100 / 3) and table["RRA@15"] == pytest.approx(100)


def test_rotation_errors_of_spun_camera_general_poses():
    R, t = _random_poses(3, 2)
    C = -torch.einsum("nji,nj->ni", R, t)
    Rp, tp = R.clone(), t.clone()
    Rp[1] = _rz(10.0) @ R[1]
    tp[1] = -(Rp[1] @ C[1])
    rot, _ = M.pairwise_errors(Rp, tp, R, t)
    assert rot.tolist() == pytest.approx([10.0, 0.0, 10.0], abs=1e-7)
    # RelPose++ ordered pairs: (0,1) (0,2) (1,0) (1,2) (2,0) (2,1)
    rot_o, _ = M.pairwise_errors(Rp, tp, R, t, ordered=True)
    assert rot_o.tolist() == pytest.approx([10, 0, 10, 10, 0, 10], abs=1e-7)


def test_rotation_angle_matches_scipy_near_0_and_180():
    angles = np.array([0.0, 1e-7, 0.5, 10.0, 90.0, 179.0, 179.9999, 180.0])
    axes = np.random.default_rng(3).normal(size=(len(angles), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    mats = Rotation.from_rotvec(np.radians(angles)[:, None] * axes).as_matrix()
    got = M.rotation_angle_deg(torch.tensor(mats))
    assert got.numpy() == pytest.approx(angles, abs=1e-5)


def _two_cams_with_centres(c0, c1):
    R = torch.eye(3, dtype=torch.float64).repeat(2, 1, 1)
    t = -torch.tensor([c0, c1], dtype=torch.float64)
    return R, t


def test_translation_sign_fold():
    R, t = _two_cams_with_centres([0, 0, 0], [1, 0, 0])
    Rf, tf = _two_cams_with_centres([0, 0, 0], [-1, 0, 0])  # direction reversed
    _, trans = M.pairwise_errors(Rf, tf, R, t)
    assert trans.item() == pytest.approx(0.0, abs=1e-9)
    a = math.radians(120)
    R1, t1 = _two_cams_with_centres([0, 0, 0], [math.cos(a), math.sin(a), 0])
    _, trans = M.pairwise_errors(R1, t1, R, t)
    assert trans.item() == pytest.approx(60.0)
    a = math.radians(40)
    R2, t2 = _two_cams_with_centres([0, 0, 0], [3 * math.cos(a), 0, 3 * math.sin(a)])
    _, trans = M.pairwise_errors(R2, t2, R, t)
    assert trans.item() == pytest.approx(40.0)


def test_zero_length_translation_is_worst():
    R, t = _two_cams_with_centres([0, 0, 0], [1, 0, 0])
    Rz, tz = _two_cams_with_centres([2, 2, 2], [2, 2, 2])  # both cameras at the same spot
    rot, trans = M.pairwise_errors(Rz, tz, R, t)
    assert rot.item() == pytest.approx(0.0, abs=1e-9)
    assert trans.item() == 90.0
    _, trans = M.pairwise_errors(R, t, Rz, tz)  # degenerate ground truth too
    assert trans.item() == 90.0


def test_accuracy_is_strict():
    err = torch.tensor([5.0, 4.999999, 15.0, 0.0])
    assert M.accuracy(err, 5) == pytest.approx(50.0)
    assert M.accuracy(err, 15) == pytest.approx(75.0)
    assert M.accuracy(torch.tensor([float("nan"), 1.0]), 5) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="empty"):
        M.accuracy(torch.tensor([]), 5)


def test_auc_equals_brute_force_mean_and_numpy_histogram():
    rng = np.random.default_rng(4)
    rot = np.concatenate([rng.uniform(0, 40, 300), [0.0, 3.0, 7.0, 29.0, 29.999, 30.0, 180.0]])
    trans = np.concatenate([rng.uniform(0, 40, 300), [0.0, 1.0, 7.0, 2.0, 29.5, 12.0, 90.0]])
    e = np.maximum(rot, trans)
    brute = 100 * np.mean([np.mean(e < k) for k in range(1, 31)])
    assert M.auc(torch.tensor(rot), torch.tensor(trans)) == pytest.approx(brute, abs=1e-10)
    # PoseDiffusion's numpy formula agrees except at e == 30.0 exactly (closed last bin)
    keep = e != 30.0
    hist, _ = np.histogram(e[keep], bins=np.arange(31))
    ref = 100 * np.mean(np.cumsum(hist / keep.sum()))
    assert M.auc(torch.tensor(rot[keep]), torch.tensor(trans[keep])) == pytest.approx(ref)
    # integer boundaries: e = 5 belongs to [5, 6): not counted at k = 5
    assert M.auc(torch.tensor([5.0]), torch.tensor([0.0])) == pytest.approx(100 * 25 / 30)


def test_nan_and_missing_cameras_are_worst_case():
    R, t = _random_poses(4, 5)
    Rn, tn = R.clone(), t.clone()
    Rn[2] = float("nan")
    rot, trans = M.pairwise_errors(Rn, tn, R, t)
    # pairs touching camera 2: (0,2), (1,2), (2,3) -> indices 1, 3, 5
    worst = [1, 3, 5]
    assert rot[worst].tolist() == [180.0] * 3 and trans[worst].tolist() == [90.0] * 3
    assert rot[[0, 2, 4]].max() < 1e-6
    table = M.summarize([{"rot_err_deg": rot, "trans_err_deg": trans}])["mean"]
    assert table["RRA@30"] == pytest.approx(50.0) and table["AUC@30"] == pytest.approx(50.0)
    valid = torch.tensor([True, True, False, True])
    rot2, trans2 = M.pairwise_errors(R, t, R, t, valid=valid)
    assert torch.equal(rot2, rot) and torch.equal(trans2, trans)
    c = M.camera_centre_errors(Rn, tn, R, t)
    assert math.isinf(c[2]) and c[[0, 1, 3]].max() < 1e-9
    with pytest.raises(ValueError, match="ground-truth"):
        M.pairwise_errors(R, t, Rn, tn)


def test_centre_accuracy_n2_is_trivial_and_displacement_fails():
    R, t = _random_poses(2, 8)
    Rp, tp = _random_poses(2, 9)  # unrelated prediction
    c = M.camera_centre_errors(Rp, tp, R, t)
    assert c.max() < 1e-9  # a similarity maps two points onto two points exactly
    # five cameras, one displaced by a whole scene scale: it must fail
    R, t = _random_poses(5, 10)
    C = -torch.einsum("nji,nj->ni", R, t)
    scale = (C - C.mean(0)).norm(dim=-1).max()
    Cp = C.clone()
    Cp[3] += scale * torch.tensor([1.0, 0, 0], dtype=torch.float64)
    tp = -torch.einsum("nij,nj->ni", R, Cp)
    c = M.camera_centre_errors(R, tp, R, t)
    assert c[3] > 0.1
    assert M.accuracy(c, 0.1) < 100.0
    # fewer than two valid cameras: nothing to align, all fail
    c = M.camera_centre_errors(R, t, R, t, valid=torch.tensor([1, 0, 0, 0, 0]).bool())
    assert torch.isinf(c).all()


def test_chance_level_of_random_predictions():
    gen = np.random.default_rng(11)
    recs = []
    for _ in range(300):
        Rg, tg = _random_poses(10, int(gen.integers(1 << 31)))
        Rp, tp = _random_poses(10, int(gen.integers(1 << 31)))
        rot, trans = M.pairwise_errors(Rp, tp, Rg, tg)
        recs.append({"rot_err_deg": rot, "trans_err_deg": trans})
    rot = torch.cat([r["rot_err_deg"] for r in recs])
    trans = torch.cat([r["trans_err_deg"] for r in recs])
    n = rot.numel()  # 13500 pairs
    assert M.chance_rra(15) == pytest.approx(100 * (math.radians(15) - math.sin(
        math.radians(15))) / math.pi)
    assert M.chance_rra(15) == pytest.approx(0.0949, abs=1e-4)
    assert M.chance_rta(15) == pytest.approx(3.4074, abs=1e-4)
    for k, (got, want) in {
        15: (M.accuracy(rot, 15), M.chance_rra(15)),
        90: (M.accuracy(rot, 90), M.chance_rra(90)),
        "t15": (M.accuracy(trans, 15), M.chance_rta(15)),
        "t45": (M.accuracy(trans, 45), M.chance_rta(45)),
    }.items():
        p = want / 100
        sigma = 100 * math.sqrt(p * (1 - p) / n)
        assert abs(got - want) < 6 * sigma + 0.02, (k, got, want)
    assert M.auc(rot, trans) == pytest.approx(M.chance_auc(30), abs=0.05)


def test_summarize_means_over_categories_not_pairs():
    good = {"category": "a", "rot_err_deg": torch.zeros(3), "trans_err_deg": torch.zeros(3)}
    bad = {"category": "b", "rot_err_deg": torch.full((3,), 50.0),
           "trans_err_deg": torch.full((3,), 50.0)}
    table = M.summarize([good, bad, bad, bad])
    assert table["per_category"]["a"]["RRA@15"] == 100.0
    assert table["per_category"]["b"]["RRA@15"] == 0.0
    assert table["per_category"]["b"]["num_pairs"] == 9
    assert table["mean"]["RRA@15"] == pytest.approx(50.0)  # pooled would give 25
    by_cat = aggregate(Protocol.POSEDIFFUSION, {"a": [good], "b": [bad, bad, bad]})
    assert by_cat["mean"] == table["mean"]


def test_protocol_registry():
    assert get_protocol("PoseDiffusion") is Protocol.POSEDIFFUSION
    with pytest.raises(ValueError, match="unknown protocol"):
        get_protocol("vggt2")
    R, t = _random_poses(4, 12)
    eye = torch.eye(3, dtype=torch.float64).repeat(4, 1, 1)
    cams = Cameras(R, t, torch.ones(4, 2), torch.zeros(4, 2), torch.ones(4, 2))
    rec = evaluate_sample("relpose", cams, cams)
    assert rec["rot_err_deg"].shape == (12,) and rec["centre_err"].shape == (4,)
    rec = evaluate_sample("posediffusion", (eye, t), cams, category="x")
    assert rec["rot_err_deg"].shape == (6,) and rec["category"] == "x"
    with pytest.raises(ValueError, match="protocol"):
        aggregate("relpose", [rec])
