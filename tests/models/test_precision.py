"""Mixed precision: autocast lowers the network only; poses, paths and losses stay float32.

Before the geometry was taken out of autocast, ``compute_loss`` under bf16 autocast refused every
batch (``R^T R`` in bf16 is off by ~1e-2, so the rotation check failed), which made the `paper`
preset (amp="bf16") unusable on a GPU.
"""

from __future__ import annotations

import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.configs.model import ModelConfig
from quacamfm.methods import build_model
from quacamfm.models.base import geometry_precision, recanonicalize
from quacamfm.training import Trainer, apply_overrides, get_preset
from quacamfm.training.trainer import build_optimizer

torch.set_num_threads(1)

D = 16


def _model(method: str, path: str = "slerp"):
    torch.manual_seed(0)
    cfg = ModelConfig(method=method, rotation_path=path, d_model=32, num_layers=2, num_heads=4,
                      ffn_dim=64, time_repeats=2)
    return build_model(cfg, build_backbone=False, feat_dim=D)


def _batch(B: int = 3, N: int = 5, seed: int = 0) -> dict:
    R = torch.from_numpy(Rotation.random(B * N, random_state=seed).as_matrix()).float()
    R = R.reshape(B, N, 3, 3)
    R = R @ R[:, :1].transpose(-1, -2)  # canonical: frame 0 = identity
    g = torch.Generator().manual_seed(seed)
    t = torch.randn(B, N, 3, generator=g)
    t = t - (R @ t[:, :1, :, None])[..., 0]
    return {"features": torch.randn(B, N, D, generator=g), "R_cam_from_world": R,
            "t_cam_from_world": t}


def _bf16():
    return torch.autocast(device_type="cpu", dtype=torch.bfloat16)


@pytest.mark.parametrize("method,path", [("quacamfm", "slerp"), ("quacamfm", "lerp"),
                                         ("posereg", "slerp"), ("diffusion", "slerp")])
def test_loss_under_bf16_autocast_is_close_to_float32(method, path):
    m = _model(method, path)
    batch = _batch()
    loss32, parts32 = m.compute_loss(batch, torch.Generator().manual_seed(3))
    with _bf16():
        loss16, parts16 = m.compute_loss(batch, torch.Generator().manual_seed(3))
    assert loss16.dtype == torch.float32 and torch.isfinite(loss16)
    # same draws, only the network's products in bf16: a few per cent at most
    assert loss16.item() == pytest.approx(loss32.item(), rel=0.05)
    for k in parts32:
        assert parts16[k] == pytest.approx(parts32[k], rel=0.1, abs=1e-3), k
    loss16.backward()
    grads = [p.grad for p in m.net.parameters()]
    assert all(g is not None and g.dtype == torch.float32 and torch.isfinite(g).all()
               for g in grads)


@pytest.mark.parametrize("method", ["quacamfm", "posereg", "diffusion"])
def test_sampling_under_bf16_autocast_keeps_float32_poses(method):
    m = _model(method).eval()
    feats = _batch(2, 4)["features"]
    with _bf16():
        out = m.sample(feats, 3, torch.Generator().manual_seed(1), steps=5)
    assert out.q.dtype == torch.float32 and out.t_cam_from_world.dtype == torch.float32
    assert torch.allclose(out.q.norm(dim=-1), torch.ones(()), atol=1e-5)
    eye = torch.eye(3).expand(2, 3, 3, 3)
    # frame 0 exactly the identity: the re-canonicalisation ran at float32
    assert torch.allclose(out.R_cam_from_world[:, :, 0], eye, atol=1e-5)
    assert out.t_cam_from_world[:, :, 0].abs().max() < 1e-5
    R = out.R_cam_from_world
    orth = (R.transpose(-1, -2) @ R - torch.eye(3)).abs().max()
    assert orth < 1e-5


def test_recanonicalize_ignores_a_surrounding_autocast():
    g = torch.Generator().manual_seed(0)
    q = torch.randn(4, 6, 4, generator=g)
    q = q / q.norm(dim=-1, keepdim=True)
    tau = torch.randn(4, 6, 3, generator=g)
    ref = recanonicalize(q, tau)
    with _bf16():
        got = recanonicalize(q, tau)
    assert torch.equal(got[0], ref[0]) and torch.equal(got[1], ref[1])
    with _bf16(), geometry_precision("cpu"):
        assert not torch.is_autocast_enabled("cpu")


def test_time_input_is_not_rounded_to_bf16():
    """t = 0.5 and 0.501 are the same number in bf16; the network must still tell them apart
    (the sinusoids reach 1000 rad per unit time)."""
    m = _model("quacamfm").eval()
    feats = _batch(1, 3)["features"]
    q = torch.zeros(1, 3, 4)
    q[..., 3] = 1.0
    tau = torch.zeros(1, 3, 3)
    assert torch.tensor(0.5).bfloat16() == torch.tensor(0.501).bfloat16()
    with torch.no_grad(), _bf16():
        tok = m.net.frame_tokens(feats)  # bf16 under autocast
        a = m.velocity_from_tokens(tok, q, tau, 0.5)[0]
        b = m.velocity_from_tokens(tok, q, tau, 0.501)[0]
    assert a.dtype == torch.float32
    assert not torch.equal(a, b)


# ---------------------------------------------------------------------------- trainer


def _cfg(synth_root, tmp_path, **over):
    ov = {"data.root": str(synth_root), "out_dir": str(tmp_path / "run"),
          "feature_cache_dir": str(tmp_path / "cache"), "optim.total_steps": 4,
          "ckpt_every": 4}
    ov.update(over)
    return apply_overrides(get_preset("tiny"), ov)


def test_trainer_bf16_on_cpu_trains_and_fp16_is_refused(synth_root, tmp_path):
    tr = Trainer(_cfg(synth_root, tmp_path, **{"optim.amp": "bf16"}))
    assert tr.amp_dtype == torch.bfloat16
    before = {k: v.clone() for k, v in tr.model.state_dict().items()}
    res = tr.fit()
    assert res.step == 4 and math.isfinite(res.last_loss)
    after = tr.model.state_dict()
    assert all(v.dtype == before[k].dtype for k, v in after.items())  # weights stay float32
    assert any(not torch.equal(after[k], before[k]) for k in before
               if before[k].is_floating_point())
    with pytest.raises(ValueError, match=r"amp='fp16' needs a CUDA device"):
        Trainer(_cfg(synth_root, tmp_path / "b", **{"optim.amp": "fp16"}))


def test_optimizer_is_fused_for_cpu_float_parameters():
    cfg = get_preset("tiny")
    opt = build_optimizer(_model("quacamfm"), cfg)
    assert opt.defaults["fused"] is True
    assert [g["weight_decay"] for g in opt.param_groups] == [cfg.optim.weight_decay, 0.0]


def test_auto_precision_takes_bf16_only_with_native_cpu_support(tmp_path):
    from quacamfm.training.trainer import cpu_has_native_bf16, resolve_amp

    flags = "fpu vme sse sse2 avx2 avx512f"
    plain = tmp_path / "plain"
    plain.write_text(f"processor\t: 0\nflags\t\t: {flags}\n\nprocessor\t: 1\nflags\t\t: {flags}\n")
    amx = tmp_path / "amx"
    amx.write_text(f"processor\t: 0\nflags\t\t: {flags} amx_bf16 amx_tile\n")
    avx = tmp_path / "avx"
    avx.write_text(f"processor\t: 0\nflags\t\t: {flags} avx512_bf16\n")
    assert not cpu_has_native_bf16(plain)
    assert cpu_has_native_bf16(amx) and cpu_has_native_bf16(avx)
    dtype, said = resolve_amp("auto", "cpu")
    assert (dtype is torch.bfloat16) == cpu_has_native_bf16()  # this machine's /proc/cpuinfo
    assert "optim.amp=auto" in said and ("bf16" if dtype is not None else "float32") in said
    # explicit values keep their meaning
    assert resolve_amp("bf16", "cpu")[0] is torch.bfloat16
    assert resolve_amp("none", "cpu")[0] is None
    assert get_preset("cpu").optim.amp == "auto"
    assert apply_overrides(get_preset("tiny"), ["optim.amp=auto"]).optim.amp == "auto"
