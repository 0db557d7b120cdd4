"""Shared set-up of the tests of the token trunks (``tests/models/test_patch_tokens.py``,
``test_context_tokens.py``): a small config on a tiny CNN with a ``G x G`` grid of ``C``
channels, the model of a catalog method, random network inputs and random reference-frame
targets, and the checks that both trunks must pass (reference frame, token reuse, bf16,
checkpoints)."""

from __future__ import annotations

import torch

from quacamfm.configs.model import ModelConfig
from quacamfm.geometry.canonical import to_reference_frame
from quacamfm.geometry.quaternion import quat_to_rotmat
from quacamfm.methods import CATALOG, build_predictor, get_method, load_checkpoint
from quacamfm.models.velocity import FrameTokenTransformer, repeat_tokens

G, C = 4, 6  # feature grid and channels: D_feat = C * G * G
D = C * G * G
METHODS = ["quacamfm", "quacamfm-lerp", "posereg", "diffusion"]


def trunk_cfg(trunk: str, method: str = "quacamfm", **kw) -> ModelConfig:
    """The small config of the ``trunk`` under test (``"patch"``, or ``"context"`` with 2
    context layers), resolved by ``method``'s catalog entry; ``kw`` overrides any field,
    ``tokens`` included."""
    base = dict(backbone="tiny_cnn", backbone_weights="random", d_model=32, num_layers=2,
                num_heads=4, ffn_dim=64, image_size=32, feature_grid=G, feature_scales=(1.0,),
                time_repeats=2, tokens=trunk)
    if trunk == "context":
        base["context_layers"] = 2
    base.update(kw)
    return get_method(method).model_config(ModelConfig(**base))


def trunk_model(trunk: str, method: str = "quacamfm", seed: int = 0, feat_dim: int = D, **kw):
    """The catalog model of ``method`` on :func:`trunk_cfg`, seeded, without a backbone."""
    torch.manual_seed(seed)
    return CATALOG[method].model(trunk_cfg(trunk, method, **kw), build_backbone=False,
                                 feat_dim=feat_dim)


def net_inputs(net: FrameTokenTransformer, B: int, N: int, seed: int = 0, dtype=torch.float32):
    """Random features ``(B, N, feat_dim)``, pose state and time (where the net takes them)."""
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(B, N, net.feat_dim, generator=g, dtype=dtype)
    pose = torch.randn(B, N, net.pose_dim, generator=g, dtype=dtype) if net.pose_dim else None
    t = torch.rand(B, generator=g, dtype=dtype) if net.use_time else None
    return feats, pose, t


def random_targets(B: int, N: int, seed: int = 0):
    """Random ``cam_from_world`` rotations and translations in the frame of camera 0."""
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(B, N, 4, generator=g)
    R = quat_to_rotmat(q / q.norm(dim=-1, keepdim=True))
    R, t = to_reference_frame(R, torch.randn(B, N, 3, generator=g), ref=0)
    return R.float(), t.float()


def assert_equivariant_to_frames_1_to_n(net: FrameTokenTransformer, B: int = 2, N: int = 5):
    """``net`` (float64, eval) gives the permuted outputs for frames 1..N-1 permuted."""
    feats, pose, t = net_inputs(net, B, N, dtype=torch.float64)
    perm = torch.tensor([0, *torch.randperm(N - 1, generator=torch.Generator().manual_seed(1))
                         .add(1).tolist()])
    assert perm.tolist() != list(range(N))
    with torch.no_grad():
        out = net(feats, pose, t)
        outp = net(feats[:, perm], None if pose is None else pose[:, perm], t)
    for name in out:
        torch.testing.assert_close(outp[name], out[name][:, perm], atol=1e-10, rtol=1e-8)


def forward_calls(monkeypatch, cls: type) -> list[tuple[int, ...]]:
    """Patch ``cls.forward`` to record the shape of its first argument on every call; the list
    of those shapes, filled as calls happen."""
    calls: list[tuple[int, ...]] = []
    orig = cls.forward

    def counted(self, z, *args, **kwargs):
        calls.append(tuple(z.shape))
        return orig(self, z, *args, **kwargs)

    monkeypatch.setattr(cls, "forward", counted)
    return calls


def sample_then_loss(model, calls: list, B: int = 2, N: int = 3) -> tuple[list, list]:
    """The calls recorded (:func:`forward_calls`) during one sampling of 4 hypotheses in 3 steps
    and during one training loss, on random features of ``B`` samples of ``N`` frames."""
    feats, _, _ = net_inputs(model.net, B, N)
    s = model.sample(feats, 4, torch.Generator().manual_seed(0), steps=3)
    assert s.R_cam_from_world.shape == (B, 4, N, 3, 3)
    assert torch.isfinite(s.t_cam_from_world).all()
    in_sampling = list(calls)
    calls.clear()
    R, tr = random_targets(B, N)
    model.compute_loss({"features": feats, "R_cam_from_world": R, "t_cam_from_world": tr},
                       torch.Generator().manual_seed(0))
    return in_sampling, list(calls)


def assert_loss_reaches_every_parameter(model, feats: torch.Tensor) -> None:
    """One training loss of ``model`` on ``feats (B, N, D)`` and random targets is finite and
    its backward pass gives every parameter of ``model.net`` a gradient."""
    B, N = feats.shape[:2]
    R, tr = random_targets(B, N)
    loss, _ = model.compute_loss({"features": feats, "R_cam_from_world": R,
                                  "t_cam_from_world": tr}, torch.Generator().manual_seed(1))
    loss.backward()
    assert torch.isfinite(loss)
    missing = [name for name, p in model.net.named_parameters() if p.grad is None]
    assert not missing, missing


def assert_frame_0_is_the_reference(net: FrameTokenTransformer, B: int = 2, N: int = 4):
    """``net`` (float64, eval): swapping frames 0 and 2 does not merely swap the outputs, every
    output moves, because the new frame 0 is the reference."""
    feats, pose, t = net_inputs(net, B, N, dtype=torch.float64)
    swap = torch.tensor([2, 1, 0, *range(3, N)])
    with torch.no_grad():
        out = net(feats, pose, t)
        outs = net(feats[:, swap], None if pose is None else pose[:, swap], t)
    for name in out:
        assert (outs[name] - out[name][:, swap]).abs().amax() > 1e-3, name
    return feats, swap


def assert_tokens_reused_over_repeats(model, tok_shape: tuple[int, ...]) -> torch.Tensor:
    """The image tokens of ``model`` (eval) on 2 samples of 3 frames, repeated 3 times, have
    ``tok_shape``, equal the tokens of the repeated features (both orders of repetition), and
    give the trunk's outputs on the repeated features; the tokens of the 2 samples returned."""
    net = model.net
    feats, pose, t = net_inputs(net, 2, 3)
    tok = net.frame_tokens(feats)
    rep = repeat_tokens(tok, 3)
    assert rep.shape == tok_shape
    torch.testing.assert_close(rep, net.frame_tokens(feats.repeat(3, 1, 1)))
    torch.testing.assert_close(tok.repeat_interleave(2, dim=0),
                               net.frame_tokens(feats.repeat_interleave(2, dim=0)))
    with torch.no_grad():
        a = net.forward_tokens(rep, pose.repeat(3, 1, 1), t.repeat(3))
        b = net(feats.repeat(3, 1, 1), pose.repeat(3, 1, 1), t.repeat(3))
    for k in a:
        torch.testing.assert_close(a[k], b[k])
    return tok


def assert_bf16_autocast_close(model, sample: bool = False) -> None:
    """Under CPU bf16 autocast, ``model``'s trunk outputs stay float32 and within 0.1 of the
    float32 ones, the loss (and, with ``sample``, a 2-step sampling) is finite, and every
    trainable parameter gets a float32 gradient."""
    net = model.net
    feats, pose, t = net_inputs(net, 2, 4)
    with torch.no_grad():
        ref = net(feats, pose, t)
    R, tr = random_targets(2, 4)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(feats, pose, t)
        loss, _ = model.compute_loss({"features": feats, "R_cam_from_world": R,
                                      "t_cam_from_world": tr}, torch.Generator().manual_seed(0))
        if sample:
            s = model.sample(feats, 2, torch.Generator().manual_seed(0), steps=2)
            assert torch.isfinite(s.t_cam_from_world).all()
    loss.backward()
    assert torch.isfinite(loss)
    for k in ref:
        assert out[k].dtype == torch.float32
        torch.testing.assert_close(out[k], ref[k], atol=0.1, rtol=0.1)
    assert all(p.grad is not None and p.grad.dtype == torch.float32
               for p in net.parameters() if p.requires_grad)


def assert_checkpoint_round_trip(run, tokens: str, **fields):
    """The untrained run at ``run`` loads with ``tokens`` and the config ``fields`` it was written
    with, into a model whose state dict and outputs equal a fresh catalog model's of the same
    seed; the loaded model and its state dict returned."""
    model, cfg = load_checkpoint(run, build_backbone=False)
    assert cfg.model.tokens == tokens and model.net.tokens == tokens
    for name, value in fields.items():
        assert getattr(cfg.model, name) == value, name
    torch.manual_seed(0)
    fresh = CATALOG["quacamfm"].model(cfg.model, build_backbone=False).eval()
    sd = model.state_dict()
    assert sd.keys() == fresh.state_dict().keys()
    for k, v in fresh.state_dict().items():
        assert torch.equal(sd[k], v), k
    feats, pose, t = net_inputs(model.net, 1, 3)
    with torch.no_grad():
        a, b = model.net(feats, pose, t), fresh.net(feats, pose, t)
    for k in a:
        assert torch.equal(a[k], b[k])
    return model, sd


def assert_checkpoint_predicts(run, method: str) -> None:
    """The predictor of ``method`` on the untrained ``run`` predicts 2 hypotheses for 3 images,
    all valid, and (for a flow method) times its parts."""
    pred = build_predictor(f"{method}:{run}", steps=2)
    item = {"images": torch.rand(3, 3, 32, 32), "R_cam_from_world": torch.eye(3).repeat(3, 1, 1)}
    p = pred.predict(item, 2, torch.Generator().manual_seed(1))
    assert p.R_cam_from_world.shape[-3:] == (3, 3, 3) and p.valid.all()
    if method != "posereg":
        floor = pred.floor_parts(item, 2, torch.Generator().manual_seed(1))
        assert floor["velocity_s"] >= 0
