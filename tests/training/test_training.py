"""Training: configs, presets, schedule, the loop, checkpoints / exact resume, NaN stop, CLI."""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path

import pytest
import torch

from quacamfm.cli.main import main as cli_main
from quacamfm.methods import build_model
from quacamfm.training import (
    NonFiniteLossError,
    TrainConfig,
    Trainer,
    apply_overrides,
    get_preset,
    load_checkpoint,
    load_config,
    read_checkpoint,
)
from quacamfm.training.schedule import build_scheduler, warmup_cosine_factor


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cache") / "features"


def tiny_cfg(synth_root, cache_dir, out, **over) -> TrainConfig:
    cfg = get_preset("tiny")
    ov = {"data.root": str(synth_root), "out_dir": str(out), "feature_cache_dir": str(cache_dir)}
    ov.update(over)
    return apply_overrides(cfg, ov)


def _params(sd):
    return {k: v.clone() for k, v in sd.items()}


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---------------------------------------------------------------------------- config


def test_cpu_proc_preset_is_the_measured_frame16k_run():
    """``cpu_proc`` is ``cpu_v2`` with the frame trunk and 16,000 steps, and resolves to the saved
    config of the run it documents (docs/generalisation/v2_frame_config.json) once given that
    run's data, cache and folder."""
    cfg = get_preset("cpu_proc")
    v2 = apply_overrides(get_preset("cpu_v2"), ["model.tokens=frame", "model.patch_pool=0",
                                                 "optim.total_steps=16000"])
    assert cfg == v2
    saved = Path(__file__).resolve().parents[2] / "docs/generalisation/v2_frame_config.json"
    run = apply_overrides(cfg, ["data.root=data/synth_proc", "out_dir=runs/v2_frame",
                                "feature_cache_dir=data/feature_cache_proc"])
    assert run == TrainConfig.from_dict(json.loads(saved.read_text()))


def test_config_round_trip_and_strictness(tmp_path):
    for name in ("paper", "cpu", "cpu_v2", "cpu_proc", "tiny"):
        cfg = get_preset(name)
        again = TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
        assert again == cfg
        assert isinstance(again.data.n_range, tuple) and isinstance(again.optim.betas, tuple)
    v2 = get_preset("cpu_v2")
    assert v2.model.tokens == "context" and v2.model.patch_pool == 2
    assert apply_overrides(v2, ["data.max_sequences=5"]).data.max_sequences == 5
    cfg = get_preset("tiny")
    d = cfg.to_dict()
    for section, key in ((None, "bogus"), ("data", "nframes"), ("optim", "learning_rate"),
                         ("model", "layers")):
        bad = json.loads(json.dumps(d))
        (bad if section is None else bad[section])[key] = 1
        with pytest.raises(ValueError, match=key):
            TrainConfig.from_dict(bad)
    # a config.json with an unknown key is refused naming the file
    path = tmp_path / "config.json"
    bad = json.loads(json.dumps(d))
    bad["optim"]["lr_max"] = 1.0
    path.write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="config.json"):
        load_config(path)
    with pytest.raises(FileNotFoundError, match="nothere"):
        load_config(tmp_path / "nothere.json")
    # dotted overrides, parsed values, validation
    c2 = apply_overrides(cfg, ["optim.lr=2e-3", "model.num_layers=2", "data.n_range=3,5",
                               "optim.ema_decay=none", "optim.amp=bf16"])
    assert c2.optim.lr == 2e-3 and c2.model.num_layers == 2 and c2.data.n_range == (3, 5)
    assert c2.optim.ema_decay is None and c2.optim.amp == "bf16"
    assert cfg.optim.lr == 1e-3  # the original is unchanged
    with pytest.raises(ValueError, match="optim.nope"):
        apply_overrides(cfg, ["optim.nope=1"])
    with pytest.raises(ValueError, match="amp"):
        apply_overrides(cfg, ["optim.amp=fp8"])
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(cfg, ["optim.lr"])
    with pytest.raises(ValueError, match="backbone_frozen"):
        apply_overrides(cfg, ["model.backbone_frozen=false"])  # cache needs a frozen backbone


def test_warmup_cosine_schedule_hand_values():
    # warm-up 2 of 6 steps: 1/2, 1, then cosine over 4 steps: 1, (1+cos(pi/4))/2, 1/2, ...
    want = [0.5, 1.0, 1.0, (1 + math.cos(math.pi / 4)) / 2, 0.5,
            (1 + math.cos(3 * math.pi / 4)) / 2, 0.0, 0.0]
    got = [warmup_cosine_factor(s, 2, 6) for s in range(8)]
    assert got == pytest.approx(want, abs=1e-12)
    assert warmup_cosine_factor(10, 0, 10, min_lr_ratio=0.1) == pytest.approx(0.1)
    opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=0.2)
    sch = build_scheduler(opt, 2, 6)
    lrs = []
    for _ in range(6):
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sch.step()
    assert lrs == pytest.approx([0.2 * w for w in want[:6]], abs=1e-12)


# ---------------------------------------------------------------------------- training


def test_tiny_trains_end_to_end_and_reloads(synth_root, cache_dir, tmp_path):
    cfg = tiny_cfg(synth_root, cache_dir, tmp_path / "run")
    res = Trainer(cfg).fit()
    out = tmp_path / "run"
    assert res.step == 6 and res.checkpoint == out / "checkpoint.pt"
    assert load_config(out / "config.json") == cfg
    rows = _csv_rows(out / "metrics.csv")
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    for key in ("lr", "loss", "omega", "taudot", "rot", "trans", "samples_per_s"):
        assert all(math.isfinite(float(r[key])) for r in rows), key
    # lr logged is the one used at each step (warm-up then cosine), hand values
    assert float(rows[0]["lr"]) == pytest.approx(0.5e-3)
    assert float(rows[4]["lr"]) == pytest.approx(0.5e-3)
    # the loss is the weighted sum of its logged parts (weights 1, 1, 0.1, 2)
    r = rows[0]
    total = float(r["omega"]) + float(r["taudot"]) + 0.1 * float(r["rot"]) + 2 * float(r["trans"])
    assert float(r["loss"]) == pytest.approx(total, rel=1e-5)

    ckpt = read_checkpoint(out)
    assert ckpt["step"] == 6 and ckpt["ema"] is not None
    model, cfg2 = load_checkpoint(out, build_backbone=False)
    assert cfg2 == cfg and not model.training
    ema = {k[len("module."):]: v for k, v in ckpt["ema"].items() if k.startswith("module.")}
    for k, v in model.state_dict().items():
        assert torch.equal(v, ema[k]), k
    # EMA differs from the raw weights (decay 0.9 over 6 steps)
    assert any(not torch.equal(ckpt["model"][k], ema[k]) for k in ema
               if ckpt["model"][k].is_floating_point())
    raw, _ = load_checkpoint(out, use_ema=False, build_backbone=False)
    for k, v in raw.state_dict().items():
        assert torch.equal(v, ckpt["model"][k]), k


@pytest.mark.parametrize("standardize,amp", [(False, "none"), (True, "none"), (True, "bf16")])
def test_resume_is_exact(synth_root, cache_dir, tmp_path, standardize, amp):
    over = {"model.feature_standardize": standardize, "optim.amp": amp}
    full = tiny_cfg(synth_root, cache_dir, tmp_path / "full", **over)
    Trainer(full).fit()
    a = read_checkpoint(tmp_path / "full")

    part = tiny_cfg(synth_root, cache_dir, tmp_path / "part", **over)
    t = Trainer(part)
    t.fit(stop_at=4)  # "killed" after step 4; the last checkpoint is from step 3
    assert read_checkpoint(tmp_path / "part")["step"] == 3
    # a fresh process: new trainer, resume from disk
    r = Trainer(part, resume=True)
    assert r.step == 3
    r.fit()
    b = read_checkpoint(tmp_path / "part")
    assert b["step"] == a["step"] == 6
    assert a["data"] == b["data"]
    for what in ("model", "ema"):
        assert a[what].keys() == b[what].keys()
        for k in a[what]:
            assert torch.equal(a[what][k], b[what][k]), f"{what}.{k}"
    for sa, sb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        for k in sa:
            assert torch.equal(torch.as_tensor(sa[k]), torch.as_tensor(sb[k]))
    assert torch.equal(a["rng"]["flow"], b["rng"]["flow"])
    # the metrics file matches the uninterrupted run, row by row (timing columns aside)
    ra, rb = _csv_rows(tmp_path / "full" / "metrics.csv"), _csv_rows(tmp_path / "part" /
                                                                      "metrics.csv")
    keys = ["step", "epoch", "lr", "loss", "omega", "taudot", "rot", "trans", "grad_norm"]
    assert [[x[k] for k in keys] for x in ra] == [[x[k] for k in keys] for x in rb]


def test_images_path_without_cache(synth_root, tmp_path):
    cfg = apply_overrides(get_preset("tiny"), {
        "data.root": str(synth_root), "out_dir": str(tmp_path / "img"),
        "cache_features": False, "optim.total_steps": 2, "optim.ema_decay": None})
    t = Trainer(cfg)
    assert t.model.backbone is not None
    before = _params(t.model.net.state_dict())
    res = t.fit()
    assert res.step == 2 and not (tmp_path / "img" / "feature_cache").exists()
    after = t.model.net.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    assert read_checkpoint(tmp_path / "img")["ema"] is None


def test_corrupt_and_foreign_checkpoints_refused(synth_root, cache_dir, tmp_path):
    cfg = tiny_cfg(synth_root, cache_dir, tmp_path / "run", **{"optim.total_steps": 3})
    Trainer(cfg).fit()
    path = tmp_path / "run" / "checkpoint.pt"
    data = path.read_bytes()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "checkpoint.pt").write_bytes(data[: len(data) // 2])  # truncated
    with pytest.raises(ValueError, match="checkpoint.pt"):
        read_checkpoint(bad)
    (bad / "checkpoint.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(ValueError, match="checkpoint.pt"):
        load_checkpoint(bad)
    torch.save({"weights": torch.zeros(2)}, bad / "checkpoint.pt")  # readable but foreign
    with pytest.raises(ValueError, match="not a QuacamFM training checkpoint"):
        read_checkpoint(bad / "checkpoint.pt")
    with pytest.raises(FileNotFoundError, match="missing"):
        read_checkpoint(tmp_path / "missing")


def test_mismatched_config_refused(synth_root, cache_dir, tmp_path):
    out = tmp_path / "run"
    cfg = tiny_cfg(synth_root, cache_dir, out, **{"optim.total_steps": 3})
    Trainer(cfg).fit()
    other = apply_overrides(cfg, {"model.d_model": 64, "optim.total_steps": 6})
    with pytest.raises(ValueError, match=r"checkpoint.pt.*d_model"):
        Trainer(other, resume=True)
    # weights that do not fit the config are refused too (config.json edited behind our back)
    (out / "config.json").write_text(json.dumps(other.to_dict()))
    ckpt = read_checkpoint(out)
    ckpt["config"] = other.to_dict()
    torch.save(ckpt, out / "checkpoint.pt")
    with pytest.raises(ValueError, match="checkpoint.pt"):
        load_checkpoint(out, build_backbone=False)


def test_checkpoint_from_before_a_new_model_field_still_loads(synth_root, cache_dir, tmp_path):
    """A ModelConfig field added after a checkpoint was written is read as its default."""
    out = tmp_path / "run"
    cfg = tiny_cfg(synth_root, cache_dir, out, **{"optim.total_steps": 2})
    Trainer(cfg).fit()
    ckpt = read_checkpoint(out)
    assert cfg.model.feature_standardize is False  # its default
    del ckpt["config"]["model"]["feature_standardize"]  # as written before the field existed
    torch.save(ckpt, out / "checkpoint.pt")
    old = json.loads((out / "config.json").read_text())
    del old["model"]["feature_standardize"]
    (out / "config.json").write_text(json.dumps(old))
    _, loaded = load_checkpoint(out, build_backbone=False)
    assert loaded.model.feature_standardize is False
    # ... but a field the checkpoint records with another value is still refused
    ckpt["config"]["model"]["time_repeats"] = cfg.model.time_repeats + 1
    torch.save(ckpt, out / "checkpoint.pt")
    with pytest.raises(ValueError, match="model.time_repeats: checkpoint 3 vs config 2"):
        load_checkpoint(out, build_backbone=False)


def test_nan_loss_stops_and_keeps_last_checkpoint(synth_root, cache_dir, tmp_path):
    out = tmp_path / "run"
    cfg = tiny_cfg(synth_root, cache_dir, out)
    calls = {"n": 0}

    def factory(mcfg, build_backbone=True, feat_dim=None):
        model = build_model(mcfg, build_backbone=build_backbone, feat_dim=feat_dim)
        orig = model.compute_loss

        def compute_loss(batch, generator):
            calls["n"] += 1
            loss, parts = orig(batch, generator)
            if calls["n"] == 5:
                loss = loss * float("nan")
                calls["digest"] = hashlib.sha256((out / "checkpoint.pt").read_bytes()).hexdigest()
            return loss, parts

        model.compute_loss = compute_loss
        return model

    t = Trainer(cfg, model_factory=factory)
    with pytest.raises(NonFiniteLossError) as info:
        t.fit()
    msg = str(info.value)
    assert "step 5" in msg and "synth_" in msg and "checkpoint.pt" in msg
    ckpt = read_checkpoint(out)
    assert ckpt["step"] == 3
    digest = hashlib.sha256((out / "checkpoint.pt").read_bytes()).hexdigest()
    assert digest == calls["digest"]  # untouched since the NaN step began
    assert [int(r["step"]) for r in _csv_rows(out / "metrics.csv")] == [1, 2, 3, 4]


# ---------------------------------------------------------------------------- CLI


def test_cli_train_and_resume(synth_root, cache_dir, tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["train", "--preset", "tiny", "--data", str(synth_root), "--out", str(out),
            "--steps", "3", "--rotation-path", "lerp", "--set",
            f"feature_cache_dir={cache_dir}", "--set", "optim.lr=5e-4"]
    assert cli_main(args) == 0
    printed = capsys.readouterr().out
    assert str(out / "checkpoint.pt") in printed and "metrics.csv" in printed
    cfg = load_config(out / "config.json")
    assert cfg.model.rotation_path == "lerp" and cfg.optim.lr == 5e-4
    assert cfg.optim.total_steps == 3
    # resume to a longer schedule with the saved config
    assert cli_main(["train", "--out", str(out), "--resume", "--steps", "4"]) == 0
    assert read_checkpoint(out)["step"] == 4
    # resuming with a changed config is refused, naming the saved config and the field
    before = (out / "config.json").read_bytes()
    rc = cli_main(["train", "--out", str(out), "--resume", "--steps", "5",
                   "--set", "model.num_layers=2"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "config.json" in err and "model.num_layers: 1 -> 2" in err
    # even when the change is allowed, another architecture is refused naming the checkpoint
    rc = cli_main(["train", "--out", str(out), "--resume", "--steps", "5",
                   "--set", "model.num_layers=2", "--allow-config-change"])
    assert rc == 2
    assert "checkpoint.pt" in capsys.readouterr().err
    assert (out / "config.json").read_bytes() == before
    assert cli_main(["train", "--out", str(tmp_path / "none"), "--resume"]) == 2


def test_metric_logger_resume_truncates_exactly(tmp_path):
    from quacamfm.training.logging import MetricLogger

    log = MetricLogger(tmp_path, tensorboard=False)
    for s in range(1, 6):
        log.log({"step": s, "loss": 0.5 * s})
    log.close()
    text = (tmp_path / "metrics.csv").read_text()
    assert text.splitlines() == ["step,loss", "1,0.5", "2,1.0", "3,1.5", "4,2.0", "5,2.5"]
    log = MetricLogger(tmp_path, tensorboard=False, resume_step=3)
    assert (tmp_path / "metrics.csv").read_text() == "".join(text.splitlines(True)[:4])
    log.log({"step": 4, "loss": 9.0, "extra": 1})
    log.close()
    assert (tmp_path / "metrics.csv").read_text().splitlines()[-2:] == ["3,1.5", "4,9.0"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.csv"]


def test_export_inference_checkpoint(synth_root, cache_dir, tmp_path, capsys):
    from quacamfm.training.checkpoint import export_inference_checkpoint

    cfg = tiny_cfg(synth_root, cache_dir, tmp_path / "run")
    Trainer(cfg).fit()
    src = tmp_path / "run" / "checkpoint.pt"
    assert cli_main(["export", str(tmp_path / "run"), str(tmp_path / "emb" / "m.pt")]) == 0
    dst = tmp_path / "emb" / "m.pt"
    assert "wrote" in capsys.readouterr().out
    assert dst.stat().st_size < src.stat().st_size / 2  # no optimiser state, float16
    assert not (tmp_path / "emb" / "config.json").exists()  # one self-contained file
    ref, _ = load_checkpoint(src)
    exp, cfg2 = load_checkpoint(dst)
    assert cfg2 == cfg
    for (k, a), (k2, b) in zip(ref.state_dict().items(), exp.state_dict().items(), strict=True):
        assert k == k2 and a.dtype == b.dtype
        if a.is_floating_point():
            assert torch.allclose(a, b, rtol=1e-3, atol=1e-4), k
    full = export_inference_checkpoint(src, tmp_path / "f32" / "m.pt", half=False)
    exp32, _ = load_checkpoint(full)
    for k, v in ref.state_dict().items():
        assert torch.equal(v, exp32.state_dict()[k]), k
    # an exported checkpoint cannot be resumed
    cfg3 = apply_overrides(cfg, {"out_dir": str(tmp_path / "emb")})
    import shutil

    shutil.copy(dst, tmp_path / "emb" / "checkpoint.pt")
    with pytest.raises(ValueError, match="inference-only"):
        Trainer(cfg3, resume=True)


def test_feature_standardization_statistics_from_cache(synth_root, cache_dir, tmp_path):
    import numpy as np

    from quacamfm.models.feature_cache import FeatureCache
    from quacamfm.models.velocity import FrameTokenTransformer

    cfg = tiny_cfg(synth_root, cache_dir, tmp_path / "std", **{"model.feature_standardize": True})
    t = Trainer(cfg)
    cache = FeatureCache.open(cache_dir)
    arr = np.asarray(cache.features, dtype=np.float64)
    want_mean = torch.from_numpy(arr.mean(0)).float()
    want_std = torch.from_numpy(arr.std(0, ddof=1) + 1e-3).float()
    nets = [m for m in t.model.modules() if isinstance(m, FrameTokenTransformer)]
    assert len(nets) == 1 and nets[0].standardize
    torch.testing.assert_close(nets[0].feat_mean, want_mean, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(nets[0].feat_std, want_std, rtol=1e-5, atol=1e-5)
    assert not torch.equal(nets[0].feat_std, torch.ones_like(want_std))
    t.fit()
    model, _ = load_checkpoint(tmp_path / "std", build_backbone=False)  # EMA weights
    torch.testing.assert_close(model.net.feat_mean, want_mean, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(model.net.feat_std, want_std, rtol=1e-5, atol=1e-5)
    # statistics are those of the cached training frames: not allowed without a cache
    with pytest.raises(ValueError, match="feature_standardize"):
        tiny_cfg(synth_root, cache_dir, tmp_path / "x",
                 **{"model.feature_standardize": True, "cache_features": False})
    # the float16 export keeps the statistics exact (they scale every input feature)
    from quacamfm.training.checkpoint import export_inference_checkpoint

    dst = export_inference_checkpoint(tmp_path / "std", tmp_path / "emb" / "m.pt")
    sd = read_checkpoint(dst)["model"]
    assert sd["net.feat_mean"].dtype == torch.float32 and sd["net.feat_proj.weight"].dtype == \
        torch.float16
    exported, _ = load_checkpoint(dst, build_backbone=False)
    assert torch.equal(exported.net.feat_mean, model.net.feat_mean)
    assert torch.equal(exported.net.feat_std, model.net.feat_std)
