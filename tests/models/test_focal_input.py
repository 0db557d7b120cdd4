"""Tests of the focal-conditioned trunk (``ModelConfig.focal_input``, ``models/camera_input.py``):
the NDC conversion, the appended log-focal channels, their embedding in every token mode, the
errors on missing or bad focal lengths, the predictor's use of the item's intrinsics, the
checkpoint round trip, and that the input carries what it should (a toy where the image motion
scales with the lens)."""

from __future__ import annotations

import math

import pytest
import torch
from scipy.spatial.transform import Rotation
from tiny_run import untrained_run
from token_trunks import D, random_targets, trunk_model
from toy_scene import fit_losses

from quacamfm.configs.model import ModelConfig
from quacamfm.geometry.cameras import Cameras, focal_px_to_ndc
from quacamfm.geometry.quaternion import rotmat_geodesic
from quacamfm.methods import CATALOG, build_predictor, load_checkpoint
from quacamfm.models.camera_input import FOCAL_CHANNELS, append_focal, item_focal_ndc

torch.set_num_threads(1)


def test_focal_px_to_ndc_is_the_pytorch3d_convention():
    hw = torch.tensor([[120.0, 200.0], [300.0, 100.0]])
    f = torch.tensor([[90.0, 90.0], [25.0, 40.0]])
    assert torch.allclose(focal_px_to_ndc(f, hw), torch.tensor([[1.5, 1.5], [0.5, 0.8]]))
    cams = Cameras.from_pytorch3d(torch.eye(3).repeat(2, 1, 1), torch.zeros(2, 3),
                                  torch.tensor([[1.5, 1.5], [0.5, 0.8]]), torch.zeros(2, 2), hw)
    assert torch.allclose(cams.focal_px, f)
    with pytest.raises(ValueError, match="must end in 2"):
        focal_px_to_ndc(torch.ones(3), hw)


def test_config_field_defaults_off_and_is_checked():
    assert ModelConfig().focal_input is False
    assert ModelConfig.from_dict(ModelConfig(focal_input=True).to_dict()).focal_input is True
    with pytest.raises(ValueError, match="focal_input must be true or false"):
        ModelConfig(focal_input="yes")


def test_append_focal_adds_log_focal_and_names_bad_values():
    feats = torch.randn(2, 3, 5)
    focal = torch.tensor([1.0, 2.0, 0.5]).repeat(2, 1)[..., None].expand(2, 3, 2)
    out = append_focal(feats, focal)
    assert out.shape == (2, 3, 5 + FOCAL_CHANNELS)
    assert torch.equal(out[..., :5], feats)
    assert torch.allclose(out[..., 5:], focal.log())
    with pytest.raises(ValueError, match="needs focal_ndc"):
        append_focal(feats, None)
    with pytest.raises(ValueError, match=r"shape \(2, 3, 2\)"):
        append_focal(feats, torch.ones(2, 3))
    bad = focal.clone()
    bad[1, 2, 0] = 0.0
    with pytest.raises(ValueError, match=r"frames \[2\]"):
        append_focal(feats, bad)
    bad[1, 2, 0] = float("nan")
    with pytest.raises(ValueError, match="finite and positive"):
        append_focal(feats, bad)


def test_item_focal_ndc_reads_the_crop_intrinsics():
    item = {"focal_px": torch.tensor([[80.0, 80.0], [160.0, 160.0]]),
            "image_hw": torch.full((2, 2), 160.0)}
    assert torch.allclose(item_focal_ndc(item), torch.tensor([[1.0, 1.0], [2.0, 2.0]]))
    with pytest.raises(ValueError, match="'focal_px'"):
        item_focal_ndc({"image_hw": item["image_hw"]})


@pytest.mark.parametrize("trunk", ["frame", "patch", "context"])
def test_every_token_mode_embeds_the_focal_length(trunk):
    model = trunk_model(trunk, focal_input=True).eval()
    net = model.net
    assert (net.feat_dim, net.in_dim, model.input_dim) == (D, D + 2, D + 2)
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(2, 3, D, generator=g)
    wide = model.with_camera(feats, torch.full((2, 3, 2), 1.0))
    narrow = model.with_camera(feats, torch.full((2, 3, 2), 3.0))
    with torch.no_grad():
        a, b = net.frame_tokens(wide), net.frame_tokens(narrow)
    assert a.shape == b.shape and not torch.allclose(a, b)
    # the image part is unchanged: the difference is the focal embedding alone
    with torch.no_grad():
        emb = net.focal_embed(wide[..., D:]) - net.focal_embed(narrow[..., D:])
    diff = a - b
    assert torch.allclose(diff, emb[:, :, None] if trunk == "patch" else emb, atol=1e-5)
    with pytest.raises(ValueError, match=f"{D + 2}.*focal_input=True"):
        net.frame_tokens(feats)
    # one training loss reaches every parameter, the focal embedding included
    R, tr = random_targets(2, 3)
    model.train()
    loss, _ = model.compute_loss({"features": feats, "R_cam_from_world": R,
                                  "t_cam_from_world": tr,
                                  "focal_px": torch.linspace(60.0, 300.0, 6).reshape(2, 3, 1)
                                  .expand(2, 3, 2), "image_hw": torch.full((2, 3, 2), 160.0)},
                                 torch.Generator().manual_seed(1))
    loss.backward()
    assert torch.isfinite(loss)
    assert not [n for n, p in model.net.named_parameters() if p.grad is None]


def test_without_focal_input_the_trunk_and_its_state_are_as_before():
    plain = trunk_model("frame")
    assert plain.net.focal_embed is None and plain.net.in_dim == D and plain.input_dim == D
    assert not any("focal" in k for k in plain.state_dict())
    feats = torch.randn(1, 3, D)
    assert torch.equal(plain.with_camera(feats, None), feats)
    assert torch.equal(plain.with_camera(feats, torch.ones(1, 3, 2)), feats)  # ignored


def test_batch_features_and_sampling_use_the_batch_intrinsics():
    model = trunk_model("frame", focal_input=True).eval()
    feats = torch.randn(1, 3, D)
    batch = {"features": feats, "focal_px": torch.full((1, 3, 2), 240.0),
             "image_hw": torch.full((1, 3, 2), 160.0)}
    x = model.batch_features(batch)
    assert torch.allclose(x[..., D:], torch.full((1, 3, 2), math.log(3.0)))
    with pytest.raises(ValueError, match="'focal_px'"):
        model.batch_features({"features": feats})
    with pytest.raises(ValueError, match="encode with focal_ndc"):
        model.sample(feats, 1, torch.Generator().manual_seed(0), steps=2)
    out = model.sample(x, 2, torch.Generator().manual_seed(0), steps=2)
    assert out.R_cam_from_world.shape == (1, 2, 3, 3, 3)


def _item(focal_px: float, n: int = 3, size: int = 32) -> dict:
    return {"images": torch.rand(n, 3, size, size, generator=torch.Generator().manual_seed(3)),
            "R_cam_from_world": torch.eye(3).repeat(n, 1, 1),
            "focal_px": torch.full((n, 2), focal_px), "image_hw": torch.full((n, 2), float(size))}


def test_checkpoint_round_trip_and_the_predictor_passes_the_item_focal(tmp_path):
    run = untrained_run(tmp_path / "run", focal_input=True)
    model, cfg = load_checkpoint(run, build_backbone=False)
    assert cfg.model.focal_input and model.net.focal_embed is not None
    torch.manual_seed(0)
    fresh = CATALOG["quacamfm"].model(cfg.model, build_backbone=False)
    assert model.state_dict().keys() == fresh.state_dict().keys()
    pred = build_predictor(f"quacamfm:{run}", steps=3)
    size = cfg.model.image_size
    item = _item(16.0, size=size)
    got = pred.predict(item, 1, torch.Generator().manual_seed(1))
    # the predictor gives the model the item's focal lengths in NDC (16 px of a 32 px crop: 1.0)
    model = pred.model
    with torch.no_grad():
        feats = model.encode(item["images"][None], torch.full((1, 3, 2), 16.0 / (size / 2)))
        want = model.sample(feats, 1, torch.Generator().manual_seed(1), steps=3)
    assert torch.allclose(got.R_cam_from_world, want.R_cam_from_world[0].float(), atol=1e-6)
    other = pred.predict(_item(64.0, size=size), 1, torch.Generator().manual_seed(1))
    assert not torch.allclose(got.R_cam_from_world, other.R_cam_from_world)
    no_focal = {k: v for k, v in item.items() if k != "focal_px"}
    with pytest.raises(ValueError, match="'focal_px'"):
        pred.predict(no_focal, 1, torch.Generator().manual_seed(1))
    floor = pred.floor_parts(item, 2, torch.Generator())
    assert set(floor) == {"backbone_s", "velocity_s", "steps"}


def test_a_guessed_focal_is_warned_about_once(tmp_path, caplog):
    run = untrained_run(tmp_path / "run", focal_input=True)
    pred = build_predictor(f"quacamfm:{run}", steps=2)
    size = pred.image_size
    item = _item(16.0, size=size) | {"focal_guessed": True}
    with caplog.at_level("WARNING"):
        for _ in range(2):
            pred.predict(item, 1, torch.Generator().manual_seed(1))
    assert sum("focal lengths are a guess" in r.getMessage() for r in caplog.records) == 1


def test_the_focal_input_resolves_a_lens_ambiguity():
    """A toy where the features see the rotation through the lens: frame i shows Exp(f Log R_i)
    (a longer focal length, a larger image change for the same rotation). Every sample comes
    twice with identical features, once with f = 0.5 and once with f = 2 (so with true
    rotations 4 times apart): without f they cannot be told apart, with f they can. Same seed,
    data and steps for both models; the sampled rotations are scored against the truth."""
    S0, N = 12, 3
    g = torch.Generator().manual_seed(0)
    axis = torch.nn.functional.normalize(torch.randn(S0, N, 3, generator=g), dim=-1)
    seen_v = (axis * torch.rand(S0, N, 1, generator=g)).repeat(2, 1, 1)  # seen angles < 1 rad
    seen_v[:, 0] = 0.0  # frame 0 is the reference
    f = torch.tensor([0.5] * S0 + [2.0] * S0)

    def exp(v: torch.Tensor) -> torch.Tensor:  # true angles < 2 rad: no wrap-around
        return torch.from_numpy(Rotation.from_rotvec(v.reshape(-1, 3).double().numpy())
                                .as_matrix()).float().reshape(*v.shape[:-1], 3, 3)

    R, seen = exp(seen_v / f[:, None, None]), exp(seen_v)
    t = torch.zeros(2 * S0, N, 3)
    feats = seen.flatten(-2) @ (torch.randn(9, D, generator=g) / 3)
    batch = {"features": feats, "R_cam_from_world": R, "t_cam_from_world": t,
             "focal_px": (f * 80.0)[:, None, None].expand(2 * S0, N, 2),
             "image_hw": torch.full((2 * S0, N, 2), 160.0)}
    err = {}
    for focal_input in (False, True):
        model = trunk_model("frame", seed=0, focal_input=focal_input)
        fit_losses(model, batch, torch.Generator().manual_seed(1), 400, lr=3e-3)
        with torch.no_grad():
            out = model.eval().sample(model.batch_features(batch), 1,
                                      torch.Generator().manual_seed(2), steps=10)
        angle = rotmat_geodesic(out.R_cam_from_world[:, 0, 1:].double(), R[:, 1:].double())
        err[focal_input] = float(torch.rad2deg(angle).mean())
    assert err[True] < 0.75 * err[False], err


def test_the_benchmark_item_carries_intrinsics_for_a_focal_model(tmp_path):
    from quacamfm.evaluation.bench import bench_item

    run = untrained_run(tmp_path / "run", focal_input=True)
    pred = build_predictor(f"quacamfm:{run}", steps=2)
    item = bench_item(3, pred.image_size, torch.Generator().manual_seed(0))
    assert torch.allclose(item_focal_ndc(item), torch.full((3, 2), 2.0))
    assert pred.predict(item, 2, torch.Generator().manual_seed(1)).valid.all()
