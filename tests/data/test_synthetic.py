"""Tests of the synthetic CO3Dv2-format dataset generator (quacamfm.data.synthetic)."""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from quacamfm.data.synthetic import (
    ALL_CATEGORIES,
    PRESETS,
    SEEN_CATEGORIES,
    SYMMETRIC_CATEGORIES,
    SYNTH_VERSION,
    UNSEEN_CATEGORIES,
    Primitive,
    Scene,
    build_scene,
    generate_dataset,
    get_preset,
    look_at,
    make_sequence,
    render_view,
)
from quacamfm.data.synthetic import generate as gen_mod
from quacamfm.geometry.cameras import Cameras

TINY = get_preset("tiny")


def _jgz(path: Path):
    with gzip.open(path, "rt") as f:
        return json.load(f)


def _all_files(root: Path) -> dict[str, bytes]:
    files = sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p.relative_to(root)): p.read_bytes() for p in files}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "tiny"
    generate_dataset(out, preset="tiny", seed=0, progress=False)
    return out


def _project_p3d(X, R, T, focal, pp, H, W):
    """Independent PyTorch3D row-vector projection to pixel coordinates (u right, v down)."""
    Xc = X @ R + T
    ndc = focal * Xc[:, :2] / Xc[:, 2:3] + pp
    s = min(H, W) / 2.0
    return W / 2.0 - s * ndc[:, 0], H / 2.0 - s * ndc[:, 1], Xc[:, 2]


def _cam(R, t, f, hw):
    H, W = hw
    return Cameras(
        torch.as_tensor(R, dtype=torch.float64),
        torch.as_tensor(t, dtype=torch.float64),
        torch.tensor([f, f], dtype=torch.float64),
        torch.tensor([W / 2.0, H / 2.0], dtype=torch.float64),
        torch.tensor([float(H), float(W)], dtype=torch.float64),
    )


# ------------------------------------------------------------------------------- layout
def test_tiny_layout_and_annotations(tiny: Path):
    meta = json.loads((tiny / "synth_meta.json").read_text())
    assert meta["version"] == SYNTH_VERSION and meta["preset"] == "tiny" and meta["seed"] == 0
    assert meta["seen_categories"] == list(TINY.seen_categories)
    assert meta["unseen_categories"] == list(TINY.unseen_categories)
    assert set(meta["symmetric_categories"]) == {"synth_vase", "synth_ball"}
    assert meta["world_up"] == "+Y"
    H, W = TINY.image_hw
    cats = sorted(p.name for p in tiny.iterdir() if p.is_dir())
    assert cats == sorted(TINY.categories)
    for cat in cats:
        frames = _jgz(tiny / cat / "frame_annotations.jgz")
        seqs = _jgz(tiny / cat / "sequence_annotations.jgz")
        assert len(seqs) == TINY.sequences_for(cat)
        names = {s["sequence_name"] for s in seqs}
        assert len(names) == len(seqs)
        for s in seqs:
            assert s["category"] == cat
            assert s["point_cloud"] is None
            assert s["video"]["length"] == pytest.approx(TINY.num_frames / TINY.fps)
            assert 0.0 < s["viewpoint_quality_score"] <= 1.0
        assert len(frames) == len(seqs) * TINY.num_frames
        for f in frames:
            assert set(f) == {"sequence_name", "frame_number", "frame_timestamp", "image",
                              "depth", "mask", "viewpoint", "meta"}
            assert f["sequence_name"] in names
            n = f["frame_number"]
            seq = f["sequence_name"]
            assert f["image"]["path"] == f"{cat}/{seq}/images/frame{n + 1:06d}.jpg"
            assert f["mask"]["path"] == f"{cat}/{seq}/masks/frame{n + 1:06d}.png"
            assert f["image"]["size"] == [H, W]
            assert f["depth"] is None and f["meta"] == {}
            assert f["viewpoint"]["intrinsics_format"] == "ndc_isotropic"
            assert f["frame_timestamp"] == pytest.approx(n / TINY.fps)
        # images and masks on disk (spot-check the first sequence fully)
        for f in [f for f in frames if f["sequence_name"] == seqs[0]["sequence_name"]]:
            img = Image.open(tiny / f["image"]["path"])
            assert img.format == "JPEG" and img.size == (W, H) and img.mode == "RGB"
            m = np.array(Image.open(tiny / f["mask"]["path"]))
            assert m.dtype == np.uint8 and m.shape == (H, W)
            assert set(np.unique(m)) <= {0, 255}
            assert f["mask"]["mass"] == float((m > 0).sum()) > 0
        # set lists: disjoint sequences, cover everything, reference real frames
        all_frames = {(f["sequence_name"], f["frame_number"], f["image"]["path"]) for f in frames}
        for subset in ("fewview_dev", "fewview_test"):
            lists = json.loads((tiny / cat / "set_lists" / f"set_lists_{subset}.json").read_text())
            assert set(lists) == {"train", "val", "test"}
            entries = [tuple(e) for k in ("train", "val", "test") for e in lists[k]]
            assert set(entries) == all_frames and len(entries) == len(all_frames)
            by_split = {k: {e[0] for e in v} for k, v in lists.items()}
            assert not (by_split["train"] & by_split["test"])
            assert not (by_split["val"] & (by_split["train"] | by_split["test"]))
            assert len(by_split["test"]) == 1 and len(by_split["train"]) == 2
    assert not list(tiny.parent.glob(".*.tmp"))


def test_rotations_and_camera_geometry(tiny: Path):
    for cat in TINY.categories:
        frames = _jgz(tiny / cat / "frame_annotations.jgz")
        seqs = sorted({f["sequence_name"] for f in frames})
        for f in frames:
            R = np.array(f["viewpoint"]["R"])
            T = np.array(f["viewpoint"]["T"])
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
            fl = f["viewpoint"]["focal_length"]
            assert fl[0] == fl[1] and 1.5 <= fl[0] <= 2.6
            # PyTorch3D camera centre (column form): C = -R T; it is above the ground (+Y up)
            C = -R @ T
            spec = make_sequence(TINY, 0, cat, seqs.index(f["sequence_name"]))
            assert spec.name == f["sequence_name"]
            rel = C - spec.scene.center
            elev = math.degrees(math.asin(rel[1] / np.linalg.norm(rel)))
            assert 3.0 < elev < 48.0, elev
            # the object centre is in front of the camera
            assert (spec.scene.center @ R + T)[2] > 0


# --------------------------------------------------------------------------- projection
def test_projection_lands_in_mask(tiny: Path):
    rng = np.random.default_rng(123)
    H, W = TINY.image_hw
    n_checked = 0
    for cat in TINY.categories:
        frames = _jgz(tiny / cat / "frame_annotations.jgz")
        seqs = sorted({f["sequence_name"] for f in frames})
        for f in frames[:: max(1, len(frames) // 6)]:
            spec = make_sequence(TINY, 0, cat, seqs.index(f["sequence_name"]))
            vp = f["viewpoint"]
            R, T = np.array(vp["R"]), np.array(vp["T"])
            fl, pp = np.array(vp["focal_length"]), np.array(vp["principal_point"])
            mask = np.array(Image.open(tiny / f["mask"]["path"])) > 0
            # allow one pixel of rasterisation slack
            grown = mask.copy()
            grown[1:] |= mask[:-1]
            grown[:-1] |= mask[1:]
            grown[:, 1:] |= grown[:, :-1]
            grown[:, :-1] |= grown[:, 1:]

            def inside(u, v, grown=grown):
                ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
                res = np.zeros(len(u), bool)
                res[ok] = grown[v[ok].astype(int), u[ok].astype(int)]
                return res

            X = spec.scene.interior_points(15, rng)
            u, v, z = _project_p3d(X, R, T, fl, pp, H, W)
            assert (z > 0).all()
            assert inside(u, v).mean() >= 0.98, (cat, f["frame_number"])
            # the object's centre projects near the mask centroid
            uc, vc, _ = _project_p3d(spec.scene.center[None], R, T, fl, pp, H, W)
            ys, xs = np.nonzero(mask)
            assert abs(uc[0] - (xs.mean() + 0.5)) < 0.2 * W
            assert abs(vc[0] - (ys.mean() + 0.5)) < 0.2 * H
            # control: points beside the object's bounding sphere (perpendicular to the view
            # ray) must fall outside the mask, so the check above can fail
            C = -R @ T
            c = spec.scene.center
            side = np.cross(c - C, [0.0, 1.0, 0.0])
            side /= np.linalg.norm(side)
            Xo = c + np.outer([1.6, -1.6], side) * spec.scene.radius
            uo, vo, _ = _project_p3d(Xo, R, T, fl, pp, H, W)
            assert not inside(uo, vo).any()
            n_checked += 1
    assert n_checked >= 10


# -------------------------------------------------------------------------- renderer
def test_render_sphere_matches_hand_computed_disc():
    H, W, f, d, r = 96, 128, 80.0, 4.0, 0.8
    scene = Scene("t", (Primitive("ellipsoid", (0.0, 2.0, 0.0), (r, r, r)),))
    # camera at (0, 2, d) looking down the world -Z axis: right = +X, down = -Y
    eye, tgt = np.array([[0.0, 2.0, d]]), np.array([[0.0, 2.0, 0.0]])
    R = look_at(eye, tgt)[0]
    np.testing.assert_allclose(R, [[1, 0, 0], [0, -1, 0], [0, 0, -1]], atol=1e-12)
    rgb, mask = render_view(scene, _cam(R, -R @ eye[0], f, (H, W)))
    assert rgb.shape == (H, W, 3) and rgb.dtype == np.uint8 and mask.dtype == bool
    # silhouette of a sphere: disc of radius f * r / sqrt(d^2 - r^2) around the principal point
    rad = f * r / math.sqrt(d * d - r * r)
    vv, uu = np.mgrid[0:H, 0:W] + 0.5
    ref = (uu - W / 2) ** 2 + (vv - H / 2) ** 2 <= rad**2
    assert (mask != ref).sum() <= 2 * math.pi * rad * 0.1 + 2


def test_render_box_and_cylinder_silhouettes():
    H, W, f = 80, 100, 60.0
    # box seen head-on along its z axis: silhouette = front face, half sizes f*a/(d - az)
    ax, ay, az, d = 0.6, 0.4, 0.3, 3.0
    scene = Scene("t", (Primitive("box", (0.0, 1.0, 0.0), (ax, ay, az)),))
    R = look_at(np.array([[0.0, 1.0, d]]), np.array([[0.0, 1.0, 0.0]]))[0]
    _, mask = render_view(scene, _cam(R, -R @ np.array([0.0, 1.0, d]), f, (H, W)))
    ys, xs = np.nonzero(mask)
    hw_u, hw_v = f * ax / (d - az), f * ay / (d - az)
    assert abs((xs.max() - xs.min() + 1) - 2 * hw_u) <= 1.5
    assert abs((ys.max() - ys.min() + 1) - 2 * hw_v) <= 1.5
    # cylinder (frustum with equal radii) seen from straight above: disc of radius f r / (d - h)
    r, h, d = 0.5, 0.4, 3.0
    scene = Scene("t", (Primitive("frustum", (0.0, 0.5, 0.0), (r, r, h)),))
    R_down = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # looking down -Y, rows right/down
    eye = np.array([0.0, 0.5 + d, 0.0])
    _, mask = render_view(scene, _cam(R_down, -R_down @ eye, f, (H, W)))
    rad = f * r / (d - h)
    vv, uu = np.mgrid[0:H, 0:W] + 0.5
    ref = (uu - W / 2) ** 2 + (vv - H / 2) ** 2 <= rad**2
    assert (mask != ref).sum() <= 2 * math.pi * rad * 0.1 + 2
    with pytest.raises(ValueError, match="one camera"):
        render_view(scene, Cameras.stack([_cam(R_down, -R_down @ eye, f, (H, W))] * 2))


def test_look_at_points_target_to_principal_point():
    rng = np.random.default_rng(0)
    eye = rng.normal(size=(20, 3)) * 3 + np.array([0, 5.0, 0])
    tgt = rng.normal(size=(20, 3))
    roll = rng.uniform(-0.2, 0.2, 20)
    R = look_at(eye, tgt, roll)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    xc = np.einsum("nij,nj->ni", R, tgt - eye)
    np.testing.assert_allclose(xc[:, :2], 0.0, atol=1e-9)
    assert (xc[:, 2] > 0).all()
    # without roll, image "down" (OpenCV +Y) points down in the world (+Y is up)
    R0 = look_at(eye, tgt)
    assert (R0[:, 1, 1] < 0).all()
    np.testing.assert_allclose(R0[:, 0, 1], 0.0, atol=1e-12)  # image rows stay level


# ---------------------------------------------------------------------------- symmetry
def test_symmetric_categories_are_marked_and_symmetric():
    assert set(SYMMETRIC_CATEGORIES) == {"synth_vase", "synth_bottle", "synth_ball"}
    assert len(SEEN_CATEGORIES) == 10 and len(UNSEEN_CATEGORIES) == 4
    assert not set(SEEN_CATEGORIES) & set(UNSEEN_CATEGORIES)
    H, W, f = 48, 48, 50.0

    def mask_at(scene, az):
        c = scene.center
        eye = c + 3.0 * scene.radius * np.array([math.sin(az) * 0.9, 0.436, math.cos(az) * 0.9])
        R = look_at(eye[None], c[None])[0]
        return render_view(scene, _cam(R, -R @ eye, f, (H, W)))[1]

    for cat in ALL_CATEGORIES:
        rng = np.random.default_rng(7)
        scene = build_scene(cat, rng)
        if cat in SYMMETRIC_CATEGORIES:
            for p in scene.primitives:
                assert p.center[0] == 0.0 and p.center[2] == 0.0
                np.testing.assert_allclose(p.R_world_from_local, np.eye(3))
                assert p.texture in (0, 1)
                assert p.texture == 0 or p.tex_axis == (0.0, 1.0, 0.0)
        diff = (mask_at(scene, 0.3) != mask_at(scene, 1.9)).mean()
        if cat in SYMMETRIC_CATEGORIES:
            assert diff < 0.01, cat
        elif cat in ("synth_mug", "synth_car", "synth_lamp", "synth_couch", "synth_lshape"):
            assert diff > 0.01, cat


# ------------------------------------------------------------------------- determinism
SMALL_ARGS = {"categories": ["synth_mug", "synth_ball"], "num_sequences": 2, "num_frames": 3}


def test_determinism_same_seed_same_bytes(tmp_path: Path):
    a = generate_dataset(tmp_path / "a", seed=5, progress=False, **SMALL_ARGS)
    b = generate_dataset(tmp_path / "b", seed=5, progress=False, **SMALL_ARGS)
    c = generate_dataset(tmp_path / "c", seed=6, progress=False, **SMALL_ARGS)
    fa, fb, fc = _all_files(a), _all_files(b), _all_files(c)
    assert fa == fb
    assert len(fa) == 2 * (2 * 2 * 3 + 4) + 1
    assert fa["synth_mug/frame_annotations.jgz"] != fc["synth_mug/frame_annotations.jgz"]
    imgs_a = sorted(k for k in fa if k.endswith(".jpg"))
    imgs_c = sorted(k for k in fc if k.endswith(".jpg"))
    assert [fa[k] for k in imgs_a] != [fc[k] for k in imgs_c]


def test_workers_give_identical_bytes(tmp_path: Path):
    args = {"categories": ["synth_chair"], "num_sequences": 2, "num_frames": 2}
    a = generate_dataset(tmp_path / "w1", seed=1, workers=1, progress=False, **args)
    b = generate_dataset(tmp_path / "w2", seed=1, workers=2, progress=False, **args)
    assert _all_files(a) == _all_files(b)


def test_sequences_stable_under_category_selection():
    p1 = get_preset("small")
    p2 = get_preset("small", categories=["synth_teddy"], num_sequences=3)
    s1, s2 = make_sequence(p1, 3, "synth_teddy", 2), make_sequence(p2, 3, "synth_teddy", 2)
    assert s1.name == s2.name and s1.scene == s2.scene
    torch.testing.assert_close(s1.cameras.R_cam_from_world, s2.cameras.R_cam_from_world)


def test_low_quality_scores_exist_and_are_poor_captures():
    p = PRESETS["default"]
    specs = [make_sequence(p, 0, "synth_car", j) for j in range(80)]
    scores = np.array([s.viewpoint_quality_score for s in specs])
    low = scores < 0.5
    assert 1 <= low.sum() <= 20
    assert (scores[~low] == 1.0).all() and (scores[low] >= 0.05).all()
    sweeps = np.array([s.info["sweep_turns"] for s in specs])
    assert sweeps[low].max() < sweeps[~low].min()


# ---------------------------------------------------------------- atomicity and refusal
def test_refuses_non_empty_output_and_overwrite_replaces(tmp_path: Path):
    out = tmp_path / "ds"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    with pytest.raises(ValueError, match="not empty"):
        generate_dataset(out, progress=False, **SMALL_ARGS)
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    generate_dataset(out, progress=False, overwrite=True, **SMALL_ARGS)
    # the user's file is kept: --overwrite replaces only what an earlier synth wrote
    assert (out / "keep.txt").read_text() == "precious" and (out / "synth_meta.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        generate_dataset(tmp_path / "file", progress=False, **SMALL_ARGS)


def test_interrupted_run_leaves_nothing(tmp_path: Path, monkeypatch):
    calls = {"n": 0}
    real = gen_mod.render_view

    def flaky(scene, camera):
        calls["n"] += 1
        if calls["n"] > 4:
            raise KeyboardInterrupt
        return real(scene, camera)

    monkeypatch.setattr(gen_mod, "render_view", flaky)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset(tmp_path / "ds", progress=False, **SMALL_ARGS)
    assert calls["n"] == 5
    assert list(tmp_path.iterdir()) == []


def test_bad_arguments():
    with pytest.raises(ValueError, match="synth_nope"):
        get_preset("tiny", categories=["synth_nope"])
    with pytest.raises(ValueError, match="bogus"):
        get_preset("tiny", bogus=1)
    with pytest.raises(ValueError, match="huge"):
        get_preset("huge")
    with pytest.raises(ValueError, match="seed"):
        make_sequence(TINY, -1, "synth_mug", 0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        TINY.num_frames = 3  # type: ignore[misc]


def test_presets_are_frozen_and_sized():
    assert SYNTH_VERSION == "1.0"
    d = PRESETS["default"]
    n_seq = sum(d.sequences_for(c) for c in d.categories)
    assert n_seq >= 2000 and d.num_frames >= 50 and d.image_hw == (144, 192)
    assert len(TINY.seen_categories) == 3 and len(TINY.unseen_categories) == 2
    assert get_preset("tiny", num_sequences=1).sequences_per_unseen == 1


# ------------------------------------------------------------------------------------ CLI
def test_cli_synth(tmp_path: Path, capsys):
    from quacamfm.cli.main import main

    out = tmp_path / "cli"
    argv = ["synth", str(out), "--preset", "tiny", "--categories", "synth_ball",
            "--num-sequences", "1", "--num-frames", "2", "--seed", "3", "--no-progress"]
    assert main(argv) == 0
    frames = _jgz(out / "synth_ball" / "frame_annotations.jgz")
    assert len(frames) == 2
    meta = json.loads((out / "synth_meta.json").read_text())
    assert meta["seed"] == 3 and meta["unseen_categories"] == ["synth_ball"]
    assert main(argv) == 2  # refuses to overwrite
    assert "not empty" in capsys.readouterr().err
    assert main([*argv, "--overwrite"]) == 0
    assert main(["synth", str(tmp_path / "x"), "--categories", "synth_nope"]) == 2


def test_cli_synth_offers_every_preset():
    from quacamfm.cli.main import build_parser

    parser = build_parser()
    for name in PRESETS:
        assert parser.parse_args(["synth", "out", "--preset", name]).preset == name
