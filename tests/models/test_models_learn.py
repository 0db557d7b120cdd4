"""Every learned method learns: on a toy scene whose image features encode the cameras, a few
hundred optimiser steps lower the loss and bring the sampled poses closer to the truth.

A wrong sign in a loss or a target (a flow that runs backwards, a denoiser that predicts the
negated noise, a regressor pulled away from its target) fails these tests; shape and finiteness
checks alone would not notice it.

The toy scene: S scenes of N cameras with random canonical poses (frame 0 = identity); the
"image feature" of camera i is a fixed random linear map of its true pose (its rotation matrix
and translation) plus a little noise, so a model can read the pose from the features.
"""

from __future__ import annotations

import pytest
import torch
from toy_scene import fit_losses

from quacamfm.configs.model import ModelConfig
from quacamfm.geometry.canonical import to_reference_frame
from quacamfm.geometry.quaternion import quat_to_rotmat
from quacamfm.methods import CATALOG, get_method

S, N, D = 24, 3, 24  # scenes, cameras per scene, feature size


def _scenes(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(S, N, 4, generator=g)
    R = quat_to_rotmat(q / q.norm(dim=-1, keepdim=True))
    t = torch.randn(S, N, 3, generator=g)
    R, t = to_reference_frame(R, t, ref=0)
    pose = torch.cat([R.flatten(-2), t], -1)  # (S, N, 12)
    W = torch.randn(12, D, generator=g) / 12 ** 0.5
    feats = pose @ W + 0.01 * torch.randn(S, N, D, generator=g)
    return feats.float(), R.float(), t.float()


def _model(method: str):
    cfg = get_method(method).model_config(ModelConfig(
        backbone="tiny_cnn", backbone_weights="random", d_model=64, num_heads=4, ffn_dim=128,
        num_layers=2, image_size=32, feature_grid=1, feature_scales=(1.0,), time_repeats=4))
    torch.manual_seed(0)
    return CATALOG[method].model(cfg, build_backbone=False, feat_dim=D)


def _rel_rot_err_deg(R_hat: torch.Tensor, R: torch.Tensor) -> float:
    """Mean geodesic error (degrees) of the relative rotations of every camera pair."""
    rel_hat = R_hat[..., :, None, :, :] @ R_hat[..., None, :, :, :].transpose(-1, -2)
    rel = R[..., :, None, :, :] @ R[..., None, :, :, :].transpose(-1, -2)
    tr = (rel_hat.double() * rel.double()).sum((-1, -2))
    ang = torch.rad2deg(torch.arccos(((tr - 1) / 2).clamp(-1, 1)))
    i, j = torch.triu_indices(N, N, 1)
    return float(ang[..., i, j].mean())


def _pose_error(model, feats, R, steps) -> float:
    model.eval()
    out = model.sample(feats, 1, torch.Generator().manual_seed(7), steps=steps)
    model.train()
    return _rel_rot_err_deg(out.R_cam_from_world[:, 0], R)


@pytest.mark.parametrize("method,iters,steps", [
    ("quacamfm", 400, 10), ("quacamfm-lerp", 400, 10), ("posereg", 300, None),
    ("diffusion", 400, None),
])
def test_method_learns_a_toy_scene(method, iters, steps):
    torch.set_num_threads(1)
    feats, R, t = _scenes()
    model = _model(method)
    batch = {"features": feats, "R_cam_from_world": R, "t_cam_from_world": t}
    g = torch.Generator().manual_seed(1)
    err_before = _pose_error(model, feats, R, steps)
    losses = fit_losses(model, batch, g, iters, lr=3e-3)
    first, last = sum(losses[:20]) / 20, sum(losses[-20:]) / 20
    err_after = _pose_error(model, feats, R, steps)
    assert last < 0.6 * first, (method, first, last)
    # chance is about 126 degrees here; a flow run backwards or a wrong-signed target stays
    # there or gets worse
    assert err_after < 0.7 * err_before, (method, err_before, err_after)
