"""The ``static`` reference method: its RRA@k is exactly the share of true pairs within k
degrees of each other, and it claims nothing about translation."""

from __future__ import annotations

import torch

from quacamfm.evaluation.metrics import accuracy, pairwise_errors, rotation_angle_deg
from quacamfm.geometry.quaternion import rotvec_to_rotmat
from quacamfm.methods.catalog import build_predictor
from quacamfm.methods.reference import StaticPredictor


def test_static_rra_is_the_share_of_true_pairs_within_the_threshold():
    # cameras turning about the y axis by 0, 5, 12, 40 and 100 degrees (world-to-camera)
    deg = torch.tensor([0.0, 5.0, 12.0, 40.0, 100.0], dtype=torch.float64)
    axis = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    R_gt = rotvec_to_rotmat(torch.deg2rad(deg)[:, None] * axis)
    t_gt = torch.randn(5, 3, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    item = {"images": torch.zeros(5, 3, 8, 8)}
    p = build_predictor("static")
    assert isinstance(p, StaticPredictor)
    pred = p.predict(item, 3, torch.Generator().manual_seed(1))
    assert pred.R_cam_from_world.shape == (3, 5, 3, 3) and pred.valid.all()
    assert torch.equal(pred.R_cam_from_world[0], pred.R_cam_from_world[2])
    rot, trans = pairwise_errors(pred.R_cam_from_world[0].double(),
                                 pred.t_cam_from_world[0].double(), R_gt, t_gt)
    # the error of each pair is the true pair angle itself
    i, j = torch.triu_indices(5, 5, 1)
    true_angle = rotation_angle_deg(R_gt[j] @ R_gt[i].transpose(-1, -2))
    assert torch.allclose(rot, true_angle, atol=1e-6)
    # pairs within 15 degrees: (0,5), (0,12), (5,12) -> 3 of 10
    assert accuracy(rot, 15) == 30.0
    # zero-length relative translations: worst case, RTA 0
    assert accuracy(trans, 15) == 0.0
