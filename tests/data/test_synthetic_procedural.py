"""Tests of the procedural synthetic generator (version 2.0, presets ``proc`` / ``proc_tiny``)."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from quacamfm.data.datasets import build_dataset
from quacamfm.data.synthetic import generate_dataset, get_preset, make_sequence, render_view
from quacamfm.data.synthetic.generate import photometric
from quacamfm.data.synthetic.procedural import (
    HELDOUT_CAPTURES,
    PROCEDURAL_CATEGORIES,
    TRAIN_CAPTURES,
    procedural_sequence,
)
from quacamfm.data.synthetic.render import TEX_RINGS, Environment, Primitive, Scene
from quacamfm.data.synthetic.textures import bank, bank_names
from quacamfm.geometry.cameras import Cameras
from quacamfm.io.re10k import read_re10k_cameras

PT = get_preset("proc_tiny")


def _jgz(path: Path):
    with gzip.open(path, "rt") as f:
        return json.load(f)


@pytest.fixture(scope="module")
def proc_tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "proc_tiny"
    generate_dataset(out, preset="proc_tiny", seed=0, progress=False)
    return out


def test_layout_splits_and_meta(proc_tiny: Path):
    meta = json.loads((proc_tiny / "synth_meta.json").read_text())
    assert meta["version"] == "2.0" and meta["preset"] == "proc_tiny"
    assert meta["seen_categories"] == list(TRAIN_CAPTURES)
    assert meta["unseen_categories"] == list(HELDOUT_CAPTURES)
    for cat in PROCEDURAL_CATEGORIES:
        frames = _jgz(proc_tiny / cat / "frame_annotations.jgz")
        seqs = {f["sequence_name"] for f in frames}
        assert len(seqs) == 2 and len(frames) == 2 * PT.num_frames
        for f in frames:
            H, W = f["image"]["size"]
            with Image.open(proc_tiny / f["image"]["path"]) as im:
                assert im.size == (W, H)
            assert (H, W) in {tuple(hw) for hw in PT.image_hw_choices}
    # the held-out style is test only; the training styles have train sequences
    assert meta["splits"]["heldout_object"]["train"] == []
    assert len(meta["splits"]["heldout_object"]["test"]) == 2
    for cat in TRAIN_CAPTURES:
        assert len(meta["splits"][cat]["train"]) == 1


def test_loaders_read_train_heldout_and_re10k_consistently(proc_tiny: Path):
    train = build_dataset(f"synthetic:{proc_tiny}:seen", "train", (3, 4), image_size=32)
    assert len(train) == 4  # one train sequence per training capture type
    held = build_dataset(f"synthetic:{proc_tiny}:unseen", "test", 4, image_size=32)
    assert len(held) == 2
    # the walk-through test sequence is also a RealEstate10K sequence with the same cameras
    meta = json.loads((proc_tiny / "synth_meta.json").read_text())
    (txt,) = [f for f in meta["re10k_files"] if f.endswith(".txt")]
    seq = Path(txt).stem
    frames = [f for f in _jgz(proc_tiny / "proc_walk" / "frame_annotations.jgz")
              if f["sequence_name"] == seq]
    cams = read_re10k_cameras(proc_tiny / txt, image_hw=tuple(frames[0]["image"]["size"]))
    p3d = {k: torch.tensor([f["viewpoint"][k] for f in frames], dtype=torch.float64)
           for k in ("R", "T")}
    spec = make_sequence(PT, 0, "proc_walk", 1)
    assert spec.name == seq
    R_cv = cams.cameras.R_cam_from_world
    assert torch.allclose(R_cv, spec.cameras.R_cam_from_world.to(R_cv), atol=1e-5)
    # PyTorch3D row vectors: R_p3d = R_cv^T with the x / y axes flipped (independent check)
    flip = torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=torch.float64))
    assert torch.allclose(p3d["R"], (flip @ R_cv.to(torch.float64)).transpose(1, 2), atol=1e-5)
    assert len(list((proc_tiny / "re10k" / "test_images" / seq).glob("*.jpg"))) == PT.num_frames
    re = build_dataset(f"re10k:{proc_tiny / 're10k'}", "test", 4, image_size=32)
    co = build_dataset(f"co3d:{proc_tiny}:proc_walk", "test", 4, image_size=32, min_frames=4)
    a, b = re[0], co[0]
    # both canonicalise the same frames the same way (same seed, same frame order)
    assert torch.allclose(a["R_cam_from_world"], b["R_cam_from_world"], atol=1e-4)


def test_same_seed_same_bytes(tmp_path: Path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        generate_dataset(out, preset="proc_tiny", seed=3, categories=["proc_walk"],
                         num_sequences=2, num_frames=3, progress=False)
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files_a == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert any(str(f).startswith("re10k/") for f in files_a)
    for f in files_a:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_every_sequence_is_a_new_scene():
    names = set()
    for cat in TRAIN_CAPTURES:
        sizes = set()
        for j in range(3):
            s = make_sequence(PT, 0, cat, j)
            names.add(s.name)
            sizes.add(tuple(round(float(x), 6) for p in s.scene.primitives for x in p.size))
        assert len(sizes) == 3, cat
    assert len(names) == 3 * len(TRAIN_CAPTURES)


def test_heldout_style_shares_no_texture_family_or_pattern_with_training():
    train_src, held_src, rings_in_train = set(), set(), False
    for cat in PROCEDURAL_CATEGORIES:
        for j in range(6):
            rng = np.random.default_rng([7, PROCEDURAL_CATEGORIES.index(cat), j])
            scene, _, info = procedural_sequence(cat, rng, 3, (32, 32))
            (held_src if cat in HELDOUT_CAPTURES else train_src).update(info["texture_sources"])
            if cat not in HELDOUT_CAPTURES:
                rings_in_train |= any(p.texture == TEX_RINGS for p in scene.primitives)
    # value noise is the one procedural pattern both families use (generic, random colours)
    assert held_src and train_src and held_src & train_src <= {"pattern:noise"}
    assert all(s.startswith(("image:heldout_", "pattern:")) for s in held_src)
    assert not any(s.startswith("image:heldout_") for s in train_src)
    assert "pattern:rings" not in train_src and not rings_in_train
    assert len(bank("train")) == len(bank_names("train")) > len(bank("heldout")) > 0


def test_cameras_inside_rooms_look_at_something():
    for cat in ("proc_room", "proc_forward", "proc_walk"):
        for j in range(3):
            s = make_sequence(PT, 0, cat, j)
            hx, hz, hh = s.scene.env.room
            C = s.cameras.centers_world
            assert (C[:, 0].abs() < hx).all() and (C[:, 2].abs() < hz).all()
            assert ((C[:, 1] > 0) & (C[:, 1] < hh)).all()
            rgb, _ = render_view(s.scene, s.cameras[0])
            assert rgb.std() > 3  # not a blank frame


def test_object_projects_into_its_mask():
    for cat in ("proc_object", "heldout_object"):
        s = make_sequence(PT, 0, cat, 0)
        rng = np.random.default_rng(0)
        X = torch.from_numpy(s.scene.interior_points(20, rng))
        for i in (0, PT.num_frames - 1):
            cam = s.cameras[i]
            _, mask = render_view(s.scene, cam)
            Xc = X @ cam.R_cam_from_world.T + cam.t_cam_from_world
            uv = Xc[:, :2] / Xc[:, 2:] * cam.focal_px + cam.principal_px
            H, W = mask.shape
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
            u, v = uv[ok, 0].long(), uv[ok, 1].long()
            assert ok.float().mean() > 0.9 and mask[v.numpy(), u.numpy()].mean() > 0.9, cat


def _one_box_scene(**env) -> tuple[Scene, Cameras]:
    box = Primitive("box", (0.0, 0.5, 0.0), (0.5, 0.5, 0.5), image_tex=0, image_scale=1.0)
    tex = np.zeros((8, 8, 3), np.uint8)
    tex[::2, :, 0] = 255  # red / black stripes
    scene = Scene("t", (box,), Environment(**env), (tex,))
    R = torch.eye(3, dtype=torch.float64)
    cam = Cameras(R, torch.tensor([0.0, -0.5, 3.0], dtype=torch.float64),
                  torch.tensor([40.0, 40.0], dtype=torch.float64),
                  torch.tensor([32.0, 32.0], dtype=torch.float64),
                  torch.tensor([64.0, 64.0], dtype=torch.float64))
    return scene, cam


def test_image_texture_and_room_rendering():
    scene, cam = _one_box_scene()
    rgb, mask = render_view(scene, cam)
    obj = rgb[mask].astype(float)
    assert mask.sum() > 200
    # the striped image shows: red and black texels on the box, no green or blue
    assert obj[:, 0].max() > 60 and obj[:, 0].min() < 20 and obj[:, 1:].max() < 20
    # inside a room (camera centre (0, 0.5, -3)) every ray meets a wall, floor or ceiling
    scene, cam = _one_box_scene(room=(2.0, 4.0, 2.5))
    rgb, mask = render_view(scene, cam)
    assert mask.sum() > 200 and (rgb[~mask].astype(int).sum(-1) > 60).all()
    far = Cameras(cam.R_cam_from_world, torch.tensor([0.0, -0.5, 5.0], dtype=torch.float64),
                  cam.focal_px, cam.principal_px, cam.image_hw)
    with pytest.raises(ValueError, match="outside the room"):
        render_view(scene, far)
    bad = Scene("t", scene.primitives, Environment(), ())
    with pytest.raises(ValueError, match="textures"):
        render_view(bad, cam)


def test_photometric_is_deterministic_and_changes_the_image():
    spec = make_sequence(PT, 0, "proc_object", 0)
    params = spec.info["photometric"]
    assert PT.jpeg_quality_range[0] <= params["jpeg_quality"] <= PT.jpeg_quality_range[1]
    rgb, _ = render_view(spec.scene, spec.cameras[0])
    a, b = photometric(rgb, params, 0), photometric(rgb, params, 0)
    assert a.dtype == np.uint8 and a.shape == rgb.shape
    assert np.array_equal(a, b)
    assert not np.array_equal(a, rgb)
    assert not np.array_equal(a, photometric(rgb, params, 1))  # per-frame noise / exposure


def test_procedural_preset_validation():
    with pytest.raises(ValueError, match="unknown synthetic categor"):
        get_preset("proc", categories=["synth_mug"])
    with pytest.raises(ValueError, match="kind"):
        get_preset("proc", kind="nope")
    with pytest.raises(ValueError, match="does not belong"):
        make_sequence(get_preset("tiny"), 0, "proc_object", 0)
    p = get_preset("proc")
    assert p.version == "2.0" and p.sequences_for("proc_object") == 800
    assert p.sequences_for("heldout_object") == 100
    # the version 1.0 presets keep their old metadata fields
    assert "kind" not in get_preset("tiny").to_dict() and "kind" in p.to_dict()
    assert math.isclose(p.test_fraction, 0.2)


def test_max_sequences_per_category(proc_tiny: Path):
    from quacamfm.configs.train import DataConfig
    from quacamfm.data.co3d import Co3dDataset

    full = Co3dDataset(proc_tiny, categories=list(PROCEDURAL_CATEGORIES), split="test",
                       num_frames=3, image_size=16, min_frames=3, load_images=False)
    one = Co3dDataset(proc_tiny, categories=list(PROCEDURAL_CATEGORIES), split="test",
                      num_frames=3, image_size=16, min_frames=3, load_images=False,
                      max_sequences=1)
    per_cat = {}
    for s in one._seqs:
        per_cat[s.category] = per_cat.get(s.category, 0) + 1
    assert set(per_cat.values()) == {1} and one.stats["dropped_max_sequences"] >= 1
    assert len(one._seqs) < len(full._seqs)
    with pytest.raises(ValueError, match="max_sequences"):
        Co3dDataset(proc_tiny, split="test", num_frames=3, max_sequences=0)
    with pytest.raises(ValueError, match="max_sequences"):
        DataConfig(max_sequences=0)


# ------------------------------------------------------- version 2.1: affine deformations
def _look_cam(eye, target, f: float, hw: tuple[int, int]) -> Cameras:
    from quacamfm.data.synthetic.trajectory import look_at

    eye = np.asarray(eye, dtype=np.float64)[None]
    R = look_at(eye, np.asarray(target, dtype=np.float64)[None])[0]
    H, W = hw
    return Cameras(torch.from_numpy(R[None]), torch.from_numpy(-(R @ eye[0])[None]),
                   torch.tensor([[f, f]], dtype=torch.float64),
                   torch.tensor([[W / 2.0, H / 2.0]], dtype=torch.float64),
                   torch.tensor([[float(H), float(W)]], dtype=torch.float64))


def _rot(axis, ang: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
                                * ang).as_matrix()


def test_deformed_sphere_renders_as_the_equivalent_ellipsoid():
    # a sphere of radius r deformed by D = Q diag(a, b, c) Q^T is the ellipsoid with axes Q and
    # radii r (a, b, c): same silhouette and the same shading (normals by the inverse transpose)
    r, radii, Q = 0.5, np.array([1.6, 0.7, 1.1]), _rot([1.0, 2.0, 0.5], 0.8)
    D = Q @ np.diag(radii) @ Q.T
    R0 = _rot([0.0, 1.0, 0.3], 0.4)
    deformed = Primitive("ellipsoid", (0.0, 1.0, 0.0), (r, r, r), _mat(R0), deform=_mat(D))
    plain = Primitive("ellipsoid", (0.0, 1.0, 0.0), tuple(r * radii), _mat(R0 @ Q))
    env = Environment(light_dir=(0.4, 0.8, 0.45))
    hw = (72, 96)
    for eye in ((0.3, 1.8, 3.0), (-2.5, 1.2, 1.0)):
        cam = _look_cam(eye, (0.0, 1.0, 0.0), 70.0, hw)
        rgb_d, mask_d = render_view(Scene("t", (deformed,), env), cam)
        rgb_p, mask_p = render_view(Scene("t", (plain,), env), cam)
        assert mask_d.sum() > 300
        assert (mask_d != mask_p).sum() <= 0.02 * mask_d.sum()
        both = mask_d & mask_p
        diff = np.abs(rgb_d.astype(int) - rgb_p.astype(int))[both]
        assert np.median(diff) <= 1 and np.percentile(diff, 95) <= 4


def test_sheared_box_silhouette_is_the_projected_parallelepiped():
    half = np.array([0.4, 0.3, 0.5])
    D = np.array([[1.0, 0.6, 0.0], [0.0, 1.0, 0.0], [0.3, 0.0, 0.9]])
    box = Primitive("box", (0.2, 0.8, -0.1), tuple(half), _mat(_rot([0, 1, 0], 0.5)),
                    deform=_mat(D))
    A = box.world_from_local_linear()
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    world = (corners * half) @ A.T + np.asarray(box.center)
    lo, hi = box.aabb()
    assert (world >= lo - 1e-9).all() and (world <= hi + 1e-9).all()
    cam = _look_cam((1.0, 2.2, 3.2), box.center, 80.0, (96, 128))
    _, mask = render_view(Scene("t", (box,)), cam)
    uv = cam.project(torch.from_numpy(world)[None])[0].numpy()
    ys, xs = np.nonzero(mask)
    # the silhouette of a convex solid is the convex hull of its projected corners: same extent
    assert abs(xs.min() - uv[:, 0].min()) <= 1.5 and abs(xs.max() + 1 - uv[:, 0].max()) <= 1.5
    assert abs(ys.min() - uv[:, 1].min()) <= 1.5 and abs(ys.max() + 1 - uv[:, 1].max()) <= 1.5
    # interior points of the deformed box land in its mask
    pts = box.interior_points(50, np.random.default_rng(0))
    uv_in = cam.project(torch.from_numpy(pts)[None])[0].numpy().astype(int)
    u, v = uv_in[:, 0], uv_in[:, 1]
    assert mask[v, u].mean() > 0.97


def test_deform_validation():
    for bad in (((1.0, 0.0), (0.0, 1.0)), _mat(np.diag([1.0, 1.0, -1.0])),
                _mat(np.diag([1.0, 1.0, 0.01])), _mat(np.full((3, 3), np.nan))):
        with pytest.raises(ValueError, match="Primitive.deform"):
            Primitive("box", (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), deform=bad)
    with pytest.raises(ValueError, match="deform"):
        get_preset("proc", deform=1.5)
    with pytest.raises(ValueError, match="deform"):
        get_preset("tiny", deform=0.3)


def test_proc_deform_preset_deforms_training_objects_only():
    p = get_preset("proc_deform")
    assert p.version == "2.1" and p.deform > 0 and p.num_frames == 12
    assert p.to_dict()["deform"] == p.deform and "deform" not in get_preset("proc").to_dict()
    counts = {True: 0, False: 0}
    for j in range(6):
        held = make_sequence(p, 0, "heldout_object", j).scene.primitives
        assert not any(q.deform for q in held)  # the held-out style is never deformed
        for cat in ("proc_object", "proc_room"):
            for q in make_sequence(p, 0, cat, j).scene.primitives:
                counts[bool(q.deform)] += 1
                if q.deform:
                    assert np.linalg.cond(np.asarray(q.deform)) <= 20
    assert counts[True] > 0.3 * (counts[True] + counts[False]) and counts[False] > 0


def test_proc_deform_large_is_proc_deform_with_more_sequences():
    from dataclasses import replace

    small, large = get_preset("proc_deform"), get_preset("proc_deform_large")
    assert replace(large, name="proc_deform", category_counts=small.category_counts) == small
    assert [c for c, _ in large.category_counts] == [c for c, _ in small.category_counts]
    ratio = {c: n / dict(small.category_counts)[c] for c, n in large.category_counts}
    assert ratio.pop("heldout_object") == 1  # the held-out style is test-only; not scaled
    assert set(ratio.values()) == {1.8}
    # same generator: sequence j of a category is the same scene and cameras in both presets
    for cat in ("proc_object", "proc_walk"):
        a, b = make_sequence(small, 3, cat, 7), make_sequence(large, 3, cat, 7)
        assert a.name == b.name and repr(a.scene.primitives) == repr(b.scene.primitives)
        for f in ("R_cam_from_world", "t_cam_from_world", "focal_px", "image_hw"):
            assert torch.equal(getattr(a.cameras, f), getattr(b.cameras, f))


def _draws_digest(preset: str, seed: int, camera_fields: tuple[str, ...],
                  with_deform: bool) -> str:
    """SHA-256 of the scenes (kind, centre, size, optionally the deformation of every primitive),
    the ``camera_fields`` of the cameras and the names of the first 3 sequences of every
    procedural category."""
    import hashlib

    p, h = get_preset(preset), hashlib.sha256()
    for cat in PROCEDURAL_CATEGORIES:
        for j in range(3):
            s = make_sequence(p, seed, cat, j)
            for q in s.scene.primitives:
                prim = (q.kind, [round(x, 9) for x in q.center], [round(x, 9) for x in q.size])
                h.update(repr(prim + (q.deform,) if with_deform else prim).encode())
            for f in camera_fields:
                h.update(repr([round(float(x), 9)
                               for x in getattr(s.cameras, f).flatten()]).encode())
            h.update(s.name.encode())
    return h.hexdigest()


def test_version_2_0_draws_are_frozen():
    # scene and camera draws of the first sequences of the ``proc`` preset, pinned when version
    # 2.1 (deformations) was added: checked then to equal the version 2.0 generator's
    assert _draws_digest("proc", 0, ("R_cam_from_world",), with_deform=False) == (
        "9b0e06b69371aa94511383324514927803c5174d6b40615421483b31cc2ebd0f")


def _mat(M) -> tuple:
    return tuple(tuple(float(x) for x in row) for row in np.asarray(M))


def test_version_2_1_draws_are_frozen():
    # scenes (with their deformations) and cameras of the first sequences of ``proc_deform``
    # (seed 1, the seed of the recorded runs), pinned when version 2.2 (object capture ranges)
    # was added: checked then to equal the version 2.1 generator's
    fields = ("R_cam_from_world", "t_cam_from_world", "focal_px")
    assert _draws_digest("proc_deform", 1, fields, with_deform=True) == (
        "168447e53a1ce0a8ac2ff8cfaed988951468cd240742a7e4a350481f965996d9")


def test_proc_arc_is_proc_deform_with_wider_object_captures():
    from dataclasses import replace

    arc, deform = get_preset("proc_arc"), get_preset("proc_deform")
    assert arc.version == "2.2" and deform.version == "2.1"
    assert replace(arc, name="proc_deform", version="2.1", object_focal_ndc_range=(),
                   object_sweep_turns_range=()) == deform
    d = arc.to_dict()
    assert d["object_focal_ndc_range"] == (1.1, 5.0) and d["object_sweep_turns_range"] == (0.1, 1.0)
    assert "object_focal_ndc_range" not in deform.to_dict()  # version 2.1 metadata unchanged
    focal, turns = [], []
    for j in range(40):
        a, b = make_sequence(arc, 1, "proc_object", j), make_sequence(deform, 1, "proc_object", j)
        # the same object, textures, size and photometry; only the orbit differs
        assert a.name == b.name and repr(a.scene) == repr(b.scene)
        assert tuple(a.cameras.image_hw[0].tolist()) == tuple(b.cameras.image_hw[0].tolist())
        assert a.info["photometric"] == b.info["photometric"]
        assert not torch.equal(a.cameras.R_cam_from_world, b.cameras.R_cam_from_world)
        focal.append(a.info["focal_ndc"])
        turns.append(a.info["sweep_turns"])
        assert 1.1 <= focal[-1] <= 5.0 and 0.1 <= turns[-1] <= 1.0
        assert 1.1 <= b.info["focal_ndc"] <= 3.2 and 0.25 <= b.info["sweep_turns"] <= 1.0
        H, W = a.cameras.image_hw[0].tolist()
        assert torch.allclose(a.cameras.focal_px[0], torch.tensor([focal[-1] * min(H, W) / 2] * 2,
                                                                  dtype=torch.float64))
    # the widened parts of the ranges are drawn
    assert max(focal) > 3.2 and min(turns) < 0.25
    # every other capture type, the held-out style included, is version 2.1's draw for draw
    for cat in ("proc_room", "proc_forward", "proc_walk", "heldout_object"):
        for j in range(2):
            a, b = make_sequence(arc, 1, cat, j), make_sequence(deform, 1, cat, j)
            assert repr(a.scene) == repr(b.scene)
            for f in ("R_cam_from_world", "t_cam_from_world", "focal_px"):
                assert torch.equal(getattr(a.cameras, f), getattr(b.cameras, f))


def test_object_capture_range_validation():
    for name in ("object_focal_ndc_range", "object_sweep_turns_range"):
        for bad in ((2.0, 1.0), (0.0, 1.0), (1.0,), (-1.0, 0.5), (True, 1.0)):
            with pytest.raises(ValueError, match=name):
                get_preset("proc_deform", **{name: bad})
        with pytest.raises(ValueError, match=name):
            get_preset("tiny", **{name: (0.5, 0.9)})  # a version 1.0 preset has no proc_object
    with pytest.raises(ValueError, match="object_sweep_turns_range"):
        get_preset("proc_deform", object_sweep_turns_range=(0.5, 1.5))  # more than a turn
    p = get_preset("proc_tiny", object_focal_ndc_range=[4.0, 4.0])
    assert p.object_capture() == {"object_focal_ndc_range": (4.0, 4.0)}
    s = make_sequence(p, 0, "proc_object", 0)
    assert s.info["focal_ndc"] == 4.0


def test_synth_cli_offers_every_preset():
    from quacamfm.cli.main import build_parser
    from quacamfm.data.synthetic import PRESETS

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    preset = next(a for a in sub.choices["synth"]._actions if a.dest == "preset")
    assert sorted(preset.choices) == sorted(PRESETS)
