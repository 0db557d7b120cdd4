"""Mirror augmentation: the left-right mirror image of a scene and its exact cameras
(``geometry.cameras.mirror_x``, ``Co3dDataset(mirror=p)``, ``data.mirror`` in training)."""

from __future__ import annotations

import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.data.co3d import MIRROR_SUFFIX
from quacamfm.data.datasets import build_dataset
from quacamfm.geometry.cameras import mirror_x
from quacamfm.models.feature_cache import FeatureCache
from quacamfm.training import Trainer, apply_overrides, get_preset

S_DIAG = torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)


def _project(R, t, f, p, X):
    xc = X @ R.transpose(-1, -2) + t
    return xc[..., :2] / xc[..., 2:] * f + p


def test_mirror_x_projects_the_mirrored_world_to_the_mirrored_pixels():
    g = torch.Generator().manual_seed(0)
    R = torch.tensor(Rotation.random(4, random_state=0).as_matrix())
    t = torch.randn(4, 3, generator=g, dtype=torch.float64) + torch.tensor([0, 0, 8.0])
    f = torch.tensor([90.0, 80.0], dtype=torch.float64)
    p = torch.tensor([[37.0, 41.0], [50.0, 50.0], [61.5, 45.0], [40.0, 70.0]],
                     dtype=torch.float64)
    W = 100.0
    X = torch.randn(7, 3, generator=g, dtype=torch.float64)
    R2, t2, p2 = mirror_x(R, t, p, W)
    assert torch.allclose(torch.linalg.det(R2), torch.ones(4, dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(4, 3, 3)
    assert torch.allclose(R2 @ R2.transpose(-1, -2), eye)
    for i in range(4):
        u = _project(R[i], t[i], f, p[i], X)
        u2 = _project(R2[i], t2[i], f, p2[i], X * S_DIAG)
        assert torch.allclose(u2[:, 0], W - u[:, 0]) and torch.allclose(u2[:, 1], u[:, 1])
    # an involution that leaves the inputs alone
    R3, t3, p3 = mirror_x(R2, t2, p2, W)
    assert torch.allclose(R3, R) and torch.allclose(t3, t) and torch.allclose(p3, p)
    assert p[0, 0] == 37.0
    with pytest.raises(ValueError, match="one batch shape"):
        mirror_x(R, t[:2], p, W)


def _train(root, mirror, load_images=True, **options):
    return build_dataset(f"synthetic:{root}:seen", "train", 4, image_size=32,
                         load_images=load_images, seed=3,
                         **({"mirror": mirror} if mirror else {}), **options)


def test_mirrored_item_is_the_flipped_images_and_mirrored_cameras(synth_root):
    # jittered crops, so that the principal points are off the crop centre
    plain = _train(synth_root, 0.0, augment=True)
    always = _train(synth_root, 1.0, augment=True)
    a, b = plain[1], always[1]
    assert (a["principal_px"][:, 0] - 16.0).abs().max() > 0.5
    # the same frames and augmentation draws as without mirroring
    assert b["frame_keys"] == [k + MIRROR_SUFFIX for k in a["frame_keys"]]
    assert torch.allclose(b["images"], torch.flip(a["images"], dims=[-1]), atol=1e-6)
    Ra, ta = a["R_cam_from_world"].double(), a["t_cam_from_world"].double()
    Rb, tb = b["R_cam_from_world"].double(), b["t_cam_from_world"].double()
    # canonical frames commute with the mirror: S R S, S t
    assert torch.allclose(Rb, S_DIAG[:, None] * Ra * S_DIAG, atol=1e-6)
    assert torch.allclose(tb, ta * S_DIAG, atol=1e-6)
    assert torch.allclose(b["principal_px"][:, 0], 32.0 - a["principal_px"][:, 0])
    assert torch.equal(b["principal_px"][:, 1], a["principal_px"][:, 1])
    assert torch.equal(b["focal_px"], a["focal_px"])


def test_mirror_probability_and_no_draw_when_off(synth_root):
    half = _train(synth_root, 0.5, load_images=False)
    plain = _train(synth_root, 0.0, load_images=False)
    flags = []
    for i in range(len(half)):
        keys, ref = half[i]["frame_keys"], plain[i]["frame_keys"]
        flags.append(keys[0].endswith(MIRROR_SUFFIX))
        assert [k.removesuffix(MIRROR_SUFFIX) for k in keys] == ref
    assert 0 < sum(flags) < len(flags)
    # seeded: the same draw again
    again = _train(synth_root, 0.5, load_images=False)
    assert [again[i]["frame_keys"] for i in range(len(again))] == \
        [half[i]["frame_keys"] for i in range(len(half))]


def test_mirror_is_checked(synth_root):
    with pytest.raises(ValueError, match="probability"):
        _train(synth_root, 1.5)
    with pytest.raises(ValueError, match="train split"):
        build_dataset(f"synthetic:{synth_root}:seen", "test", 4, image_size=32, mirror=0.5)
    with pytest.raises(ValueError, match="DataConfig.mirror"):
        apply_overrides(get_preset("tiny"), {"data.mirror": -0.1})


def test_iter_frames_adds_every_mirrored_crop(synth_root):
    plain = dict(_train(synth_root, 0.0).iter_frames())
    both = dict(_train(synth_root, 0.5).iter_frames())
    assert len(both) == 2 * len(plain)
    for key, img in plain.items():
        assert torch.equal(both[key], img)
        assert torch.equal(both[key + MIRROR_SUFFIX], torch.flip(img, dims=[-1]))


def test_training_with_mirror_caches_both_and_refuses_a_plain_cache(synth_root, tmp_path):
    def cfg(cache, out, mirror):
        return apply_overrides(get_preset("tiny"), {
            "data.root": str(synth_root), "out_dir": str(tmp_path / out),
            "feature_cache_dir": str(tmp_path / cache), "data.mirror": mirror,
            "optim.total_steps": 2})
    res = Trainer(cfg("cache_m", "run_m", 0.5)).fit()
    assert res.step == 2
    both = FeatureCache.open(tmp_path / "cache_m")
    Trainer(cfg("cache_p", "run_p", 0.0)).fit()
    plain = FeatureCache.open(tmp_path / "cache_p")
    assert len(both) == 2 * len(plain)
    with pytest.raises(ValueError, match="no mirrored frames"):
        Trainer(cfg("cache_p", "run_x", 0.5)).fit()
    # a plain run would standardise with statistics over the mirrored frames too
    with pytest.raises(ValueError, match="holds mirrored frames"):
        Trainer(cfg("cache_m", "run_y", 0.0)).fit()
