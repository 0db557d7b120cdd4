"""Partial fine-tuning of the top backbone blocks (``model.backbone_trainable_blocks``, issue 17):
k = 0 is today's frozen backbone; k > 0 trains only the last k stages (no autograd below, eval
mode throughout), at ``optim.backbone_lr_scale`` times the learning rate, standardised with the
frozen backbone's cached statistics; checkpoints keep the fine-tuned weights; invalid
combinations are refused by name."""

from __future__ import annotations

import pytest
import torch

from quacamfm.configs.model import ModelConfig
from quacamfm.methods import build_model
from quacamfm.models.backbones import build_backbone
from quacamfm.models.feature_cache import FeatureCache
from quacamfm.training import Trainer, apply_overrides, get_preset, load_checkpoint, read_checkpoint
from quacamfm.training.trainer import build_optimizer


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("ftcache") / "features"


def ft_cfg(synth_root, cache_dir, out, k=1, **over):
    ov = {"data.root": str(synth_root), "out_dir": str(out), "feature_cache_dir": str(cache_dir),
          "cache_features": k == 0, "model.backbone_trainable_blocks": k}
    ov.update(over)
    return apply_overrides(get_preset("tiny"), ov)


def _tiny_backbone(k=0):
    return build_backbone("tiny_cnn", weights="random", frozen=True, grid=2, scales=(1.0, 0.5),
                          input_size=32, trainable_blocks=k)


def _stage_params(bb):
    """Parameter lists of the tiny trunk's four stages, bottom to top."""
    return [list(s.parameters()) for s in bb.trunk.stages()]


# ---------------------------------------------------------------------------- the backbone


def test_k0_is_the_frozen_backbone_unchanged():
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(3, 3, 32, 32, generator=gen)
    old = build_backbone("tiny_cnn", weights="random", frozen=True, grid=2, scales=(1.0, 0.5),
                         input_size=32)
    new = _tiny_backbone(0)
    assert new.trainable_blocks == 0 and new.config() == old.config()
    assert not any(p.requires_grad for p in new.parameters())
    assert torch.equal(new(x), old(x))  # bit-identical
    # the model of a k = 0 config: no trainable backbone parameter, the head's two groups only
    cfg = get_preset("tiny")
    assert cfg.model.backbone_trainable_blocks == 0 and cfg.optim.backbone_lr_scale == 0.1
    model = build_model(cfg.model)
    assert not any(p.requires_grad for p in model.backbone.parameters())
    opt = build_optimizer(model, cfg)
    assert len(opt.param_groups) == 2 and all("lr_scale" not in g for g in opt.param_groups)


def test_only_the_top_blocks_get_gradients_and_no_graph_below():
    bb = _tiny_backbone(2)
    stages = _stage_params(bb)
    assert all(p.requires_grad for s in stages[2:] for p in s)
    assert not any(p.requires_grad for s in stages[:2] for p in s)
    grad_mode = {}
    for i in range(4):  # the conv of each stage (conv + activation)
        bb.trunk.net[2 * i].register_forward_hook(
            lambda m, a, o, i=i: grad_mode.__setitem__(i, torch.is_grad_enabled()))
    bb.train()
    assert not bb.training and not any(m.training for m in bb.modules())  # eval mode kept
    x = torch.rand(4, 3, 32, 32, generator=torch.Generator().manual_seed(1))
    bb(x).square().sum().backward()
    assert grad_mode == {0: False, 1: False, 2: True, 3: True}  # no autograd below the top
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for s in stages[2:] for p in s)
    assert all(p.grad is None for s in stages[:2] for p in s)
    assert bb.config()["trainable_blocks"] == 2  # never mistaken for a frozen cache's features


def test_efficientnet_top_block_trains_and_features_start_equal():
    kw = {"weights": "random", "frozen": True, "grid": 2, "layer": "block2", "input_size": 64,
          "scales": (1.0,)}
    frozen = build_backbone("efficientnet_lite0", **kw)
    ft = build_backbone("efficientnet_lite0", trainable_blocks=1, **kw)
    trainable = {n for n, p in ft.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith("trunk.model.blocks.2.") for n in trainable)
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():  # channels-last: the same features up to rounding
        torch.testing.assert_close(ft(x), frozen(x), rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="trainable_blocks=4 exceeds the 3 stages"):
        build_backbone("efficientnet_lite0", trainable_blocks=4, **kw)  # stem, blocks 0..2


def test_invalid_backbone_settings_are_refused():
    with pytest.raises(ValueError, match="trainable_blocks=5 exceeds the 4 stages"):
        _tiny_backbone(5)
    with pytest.raises(ValueError, match="needs a frozen backbone"):
        build_backbone("tiny_cnn", weights="random", frozen=False, trainable_blocks=1)
    with pytest.raises(ValueError, match="integer >= 0, got -1"):
        _tiny_backbone(-1)


# ---------------------------------------------------------------------------- configs


def test_invalid_configs_are_refused_by_name(synth_root, cache_dir, tmp_path):
    for bad in (-1, True, 1.5):
        with pytest.raises(ValueError, match="backbone_trainable_blocks"):
            ModelConfig(backbone_trainable_blocks=bad)
    with pytest.raises(ValueError, match="backbone_trainable_blocks=2 unfreezes"):
        ModelConfig(backbone_frozen=False, backbone_trainable_blocks=2)
    with pytest.raises(ValueError, match="cache_features=True cannot be combined with "
                                         "model.backbone_trainable_blocks=1"):
        ft_cfg(synth_root, cache_dir, tmp_path / "x", **{"cache_features": True})
    for scale in (0, -0.5, "inf"):
        with pytest.raises(ValueError, match="backbone_lr_scale"):
            ft_cfg(synth_root, cache_dir, tmp_path / "x", **{"optim.backbone_lr_scale": scale})
    # standardisation without a cache still needs trainable blocks (their statistics: the cache)
    with pytest.raises(ValueError, match="feature_standardize"):
        ft_cfg(synth_root, cache_dir, tmp_path / "x", k=0,
               **{"model.feature_standardize": True, "cache_features": False})
    ok = ft_cfg(synth_root, cache_dir, tmp_path / "x", **{"model.feature_standardize": True})
    assert ok.model.backbone_trainable_blocks == 1 and not ok.cache_features
    assert get_preset("paper").optim.backbone_lr_scale == 1.0  # its behaviour before the scale


# ---------------------------------------------------------------------------- training


def test_training_moves_only_the_top_block_and_checkpoints_it(synth_root, cache_dir, tmp_path):
    out = tmp_path / "ft"
    cfg = ft_cfg(synth_root, cache_dir, out, k=1,
                 **{"model.feature_standardize": True, "optim.backbone_lr_scale": 0.5})
    t = Trainer(cfg)
    # the statistics are those of the frozen backbone's feature cache (built once here)
    mean, std = FeatureCache.open(cache_dir).statistics()
    assert torch.equal(t.model.net.feat_mean, mean) and torch.equal(t.model.net.feat_std, std)
    groups = t.optimizer.param_groups
    assert [g["lr_scale"] for g in groups] == [1.0, 1.0, 0.5, 0.5]
    bb_params = {id(p) for p in t.model.backbone.parameters()}
    assert all(id(p) in bb_params for g in groups[2:] for p in g["params"])
    before = {k: v.clone() for k, v in t.model.backbone.state_dict().items()}
    t.fit()
    assert groups[2]["lr"] == pytest.approx(0.5 * groups[0]["lr"])
    after = t.model.backbone.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed and all(k.startswith("trunk.net.6.") for k in changed), changed  # top conv
    # the checkpoint holds the fine-tuned backbone; loading restores it (EMA weights)
    ckpt = read_checkpoint(out)
    ema = {k[len("module."):]: v for k, v in ckpt["ema"].items() if k.startswith("module.")}
    model, _ = load_checkpoint(out)
    for k, v in model.backbone.state_dict().items():
        assert torch.equal(v, ema["backbone." + k]), k
    assert not torch.equal(model.backbone.state_dict()["trunk.net.6.weight"],
                           before["trunk.net.6.weight"])
    raw, _ = load_checkpoint(out, use_ema=False)
    for k, v in raw.backbone.state_dict().items():
        assert torch.equal(v, after[k]), k
    with pytest.raises(ValueError, match="need that backbone"):
        load_checkpoint(out, build_backbone=False)
    # a missing backbone tensor is an error, not silently the pretrained one
    del ckpt["ema"], ckpt["model"]["backbone.trunk.net.6.weight"]
    ckpt["ema"] = None
    torch.save(ckpt, out / "broken.pt")
    with pytest.raises(ValueError, match="trunk.net.6.weight"):
        load_checkpoint(out / "broken.pt")


def test_resume_with_trainable_blocks_is_exact(synth_root, cache_dir, tmp_path):
    over = {"model.feature_standardize": True}
    Trainer(ft_cfg(synth_root, cache_dir, tmp_path / "full", **over)).fit()
    a = read_checkpoint(tmp_path / "full")
    part = ft_cfg(synth_root, cache_dir, tmp_path / "part", **over)
    Trainer(part).fit(stop_at=4)  # the last checkpoint is from step 3
    r = Trainer(part, resume=True)
    assert [g["initial_lr"] for g in r.optimizer.param_groups] == pytest.approx(
        [1e-3, 1e-3, 1e-4, 1e-4])  # each group keeps its own peak
    r.fit()
    b = read_checkpoint(tmp_path / "part")
    for what in ("model", "ema"):
        for k in a[what]:
            assert torch.equal(a[what][k], b[what][k]), f"{what}.{k}"
