"""Bad and edge inputs to every command, run as a user would.

Each case runs ``quacamfm.cli.main.main(argv)`` in-process (a subprocess for Ctrl-C) and asserts
the exit code, that the output names the file, flag or value at fault, that no traceback and no
internal jargon reaches the user, and that nothing outside the case's output folder changed (the
shared inputs and the case's own folder are hashed before and after). Issue 15's six data-loss
cases are the ``loss*`` cases. Tiny data, built once per session.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import json
import os
import shutil
import signal
import stat
import struct
import subprocess
import sys
import time
import warnings
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from tiny_run import untrained_run

import quacamfm
from quacamfm.cli.main import main

torch.set_num_threads(1)

#: text that must never reach a user
NEVER = ("Traceback", "pickled", "fmt=", "sequence=NAME", "iter_frames()")


# ----------------------------------------------------------------------------- shared inputs
@dataclass
class World:
    root: Path
    synth: Path   # tiny synthetic dataset (12-frame sequences)
    cache: Path   # its tiny feature cache
    run: Path     # a finished tiny training run (3 steps)
    run_b: Path   # another run with another model config (d_model 16, untrained)
    photos: Path  # photo folder: images/*.jpg + transforms.json (ground truth)
    export: Path  # an earlier `quacamfm predict` export of photos
    model: Path   # an exported checkpoint of run


@pytest.fixture(scope="session")
def world(synth_root, tmp_path_factory) -> World:
    from quacamfm.app.demo import write_demo_sequences

    root = tmp_path_factory.mktemp("world")
    cache, run = root / "cache", root / "run"
    assert main(["train", "--preset", "tiny", "--data", str(synth_root), "--out", str(run),
                 "--steps", "3", "--set", f"feature_cache_dir={cache}"]) == 0
    run_b = untrained_run(root / "run_b", d_model=16, num_heads=2, ffn_dim=32)
    (photos,) = write_demo_sequences(root / "ph", num_sequences=1, num_frames=4, seed=3,
                                     image_hw=(48, 64))
    export = root / "export"
    assert main(["predict", str(photos), "--out", str(export), "--checkpoint", str(run),
                 "--steps", "2", "--no-progress"]) == 0
    model = root / "model.pt"
    assert main(["export", str(run), str(model)]) == 0
    return World(root, synth_root, cache, run, run_b, photos, export, model)


# ----------------------------------------------------------------------------- helpers
def tree_hash(path: Path, skip: Path | None = None) -> dict[str, str]:
    """{relative path: sha256 or 'dir mode'} of every entry under ``path`` except ``skip``."""
    out: dict[str, str] = {}
    if not path.exists():
        return out
    if path.is_file():
        return {".": hashlib.sha256(path.read_bytes()).hexdigest()}
    for p in sorted(path.rglob("*")):
        if skip is not None and (p == skip or skip in p.parents):
            continue
        rel = p.relative_to(path).as_posix()
        out[rel] = (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file()
                    else f"dir {stat.S_IMODE(p.stat().st_mode):o}")
    return out


def tree_stat(path: Path) -> dict[str, tuple]:
    """{relative path: (size, mtime_ns, mode)} of every entry under ``path``: any write,
    creation, removal or permission change shows (cheaper than hashing the shared inputs)."""
    out = {}
    for p in sorted(path.rglob("*")):
        st = p.stat()
        out[p.relative_to(path).as_posix()] = (st.st_size if p.is_file() else -1,
                                                st.st_mtime_ns, st.st_mode)
    return out


def photos(d: Path, n: int = 3, size: tuple[int, int] = (64, 48), seed: int = 0) -> Path:
    """``n`` random JPEG photos of ``size`` (W, H) in ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for i in range(n):
        Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(
            d / f"p{i}.jpg")
    return d


def png_header_only(path: Path, w: int, h: int) -> Path:
    """A PNG whose header says ``w x h`` (no pixel data: never decoded by a correct reader)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
                     + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))
    return path


def colmap(d: Path, image_lines: list[str]) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / "cameras.txt").write_text("1 PINHOLE 64 48 50 50 32 24\n")
    (d / "images.txt").write_text("".join(f"{ln}\n\n" for ln in image_lines))
    return d


def cams_json(path: Path, names: list[str], nan_at: int | None = None) -> Path:
    """A tiny quacamfm camera JSON with the given image names (random rotations)."""
    from scipy.spatial.transform import Rotation

    from quacamfm.io import NamedCameras, write_cameras
    from quacamfm.io.named import cameras_from_arrays

    n = len(names)
    R = Rotation.random(n, random_state=1).as_matrix()
    t = np.random.default_rng(2).normal(size=(n, 3))
    named = NamedCameras(names, cameras_from_arrays(R, t, np.full((n, 2), 50.0),
                                                    np.full((n, 2), 30.0), np.full((n, 2), 60.0)))
    write_cameras(path, named, fmt="json")
    if nan_at is not None:
        obj = json.loads(path.read_text())
        key = next(k for k in obj["cameras"][nan_at] if "t" in k.lower() and "cam" in k.lower())
        obj["cameras"][nan_at][key] = [float("nan")] * 3
        path.write_text(json.dumps(obj))
    return path


def copy(src: Path, dst: Path) -> Path:
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src, dst)
    return dst


@contextlib.contextmanager
def unprivileged():
    """Run as an ordinary user (root may write anywhere): effective uid/gid 'nobody' when
    the tests run as root, else unchanged."""
    if os.geteuid() != 0:
        yield
        return
    os.setegid(65534)
    os.seteuid(65534)
    try:
        yield
    finally:
        os.seteuid(0)
        os.setegid(0)


def readonly_dir(t: Path) -> tuple[Path, Path]:
    """A world-readable base folder (mode 755, so 'nobody' reaches it) holding an empty
    read-only folder ``ro`` (mode 555); returns ``(base, ro)``."""
    base = Path(os.path.realpath(t)) / "perm"
    base.mkdir()
    p = base
    while p != p.parent:  # let the unprivileged user reach it
        if p.stat().st_uid == os.geteuid():
            os.chmod(p, p.stat().st_mode | 0o055)
        p = p.parent
    ro = base / "ro"
    ro.mkdir()
    os.chmod(ro, 0o555)
    return base, ro


# ----------------------------------------------------------------------------- the table
@dataclass
class Case:
    id: str
    argv: Callable[[World, Path], list[str]]
    code: int
    says: tuple[str, ...] = ()        # substrings of the output; "{t}" = the case's folder
    out: str | None = None            # output path inside the case's folder (not hashed)
    setup: Callable[[World, Path], None] | None = None
    check: Callable[[World, Path, str], None] | None = None  # more assertions after the run
    unprivileged: bool = False         # run as an ordinary user (read-only folders)
    absent: tuple[str, ...] = field(default=())  # paths under t that must not exist afterwards
    xfail: str | None = None           # a known gap, owned elsewhere (strict: alerts when fixed)


def S(w: World) -> str:
    return str(w.synth)


# --- synth
def _foreign(t: Path, name: str = "out") -> None:
    (t / name).mkdir()
    (t / name / "keep.txt").write_text("mine")


def _kept(name: str = "out"):
    def check(w, t, text):
        assert (t / name / "keep.txt").read_text() == "mine"
    return check


SMALL_SYNTH = ["--categories", "synth_mug", "--num-sequences", "1", "--num-frames", "2",
               "--no-progress"]

SYNTH = [
    Case("synth-zero-sequences", lambda w, t: ["synth", f"{t}/out", "--num-sequences", "0"], 2,
         ("--num-sequences", "0"), absent=("out",)),
    Case("synth-one-frame", lambda w, t: ["synth", f"{t}/out", "--num-frames", "1"], 2,
         ("--num-frames", "1"), absent=("out",)),
    Case("synth-unknown-category", lambda w, t: ["synth", f"{t}/out", "--categories",
                                                 "synth_nope"], 2, ("synth_nope",),
         absent=("out",)),
    Case("synth-zero-workers", lambda w, t: ["synth", f"{t}/out", "--workers", "0"], 2,
         ("--workers", "0"), absent=("out",)),
    Case("synth-out-is-file", lambda w, t: ["synth", f"{t}/f", *SMALL_SYNTH], 2,
         ("{t}/f", "not a directory"), setup=lambda w, t: (t / "f").write_text("x")),
    Case("synth-out-foreign-non-empty", lambda w, t: ["synth", f"{t}/out", *SMALL_SYNTH], 2,
         ("{t}/out", "not empty", "--overwrite"), setup=lambda w, t: _foreign(t)),
    Case("loss5-synth-overwrite-keeps-foreign-files",
         lambda w, t: ["synth", f"{t}/out", *SMALL_SYNTH, "--overwrite"], 0, ("{t}/out",),
         out="out", setup=lambda w, t: _foreign(t),
         check=lambda w, t, s: (_kept()(w, t, s), (t / "out/synth_meta.json").is_file())),
    Case("synth-parent-is-file", lambda w, t: ["synth", f"{t}/f/out", *SMALL_SYNTH], 2,
         ("{t}/f", "is a file"), setup=lambda w, t: (t / "f").write_text("x")),
    Case("synth-unwritable-parent",
         lambda w, t: ["synth", f"{os.path.realpath(t)}/perm/ro/out", *SMALL_SYNTH], 2,
         ("perm/ro", "not writable"), setup=lambda w, t: readonly_dir(t), unprivileged=True),
]


# --- convert
def _npz_object_names(t: Path) -> None:
    from scipy.spatial.transform import Rotation

    R = Rotation.random(2, random_state=0).as_matrix()
    np.savez(t / "gt_cameras.npz", gtR=R, gtT=np.zeros((2, 3)), gtFL=np.ones((2, 2)),
             names=np.array(["a.jpg", {"not": "a name"}], dtype=object))


def _two_sequences(t: Path) -> None:
    frames = [{"sequence_name": s, "frame_number": i,
               "image": {"path": f"{s}/images/frame{i:06d}.jpg", "size": [48, 64]},
               "viewpoint": {"R": np.eye(3).tolist(), "T": [0, 0, 3], "focal_length": [2, 2],
                             "principal_point": [0, 0], "intrinsics_format": "ndc_isotropic"}}
              for s in ("seqA", "seqB") for i in range(2)]
    with gzip.open(t / "frame_annotations.jgz", "wt") as fh:
        json.dump(frames, fh)


Q = "0.5 0.5 0.5 0.5 0 0 1"
CONVERT = [
    Case("convert-missing-src", lambda w, t: ["convert", f"{t}/nope.json", f"{t}/o.json"], 2,
         ("{t}/nope.json",), absent=("o.json",)),
    Case("loss5-convert-dst-exists", lambda w, t: ["convert", f"{t}/a.json", f"{t}/b.json"], 2,
         ("{t}/b.json", "--overwrite"),
         setup=lambda w, t: (cams_json(t / "a.json", ["x.jpg", "y.jpg"]),
                             (t / "b.json").write_text("precious"))),
    Case("convert-dst-exists-overwrite",
         lambda w, t: ["convert", f"{t}/a.json", f"{t}/b.json", "--overwrite"], 0, ("b.json",),
         out="b.json", setup=lambda w, t: (cams_json(t / "a.json", ["x.jpg", "y.jpg"]),
                                           (t / "b.json").write_text("old"))),
    Case("convert-dst-is-src",
         lambda w, t: ["convert", f"{t}/a.json", f"{t}/a.json", "--overwrite"], 2,
         ("{t}/a.json", "is an input"), setup=lambda w, t: cams_json(t / "a.json", ["x", "y"])),
    Case("convert-dst-inside-src",
         lambda w, t: ["convert", f"{t}/model", f"{t}/model/x.json"], 2,
         ("{t}/model", "inside the input"),
         setup=lambda w, t: colmap(t / "model", [f"1 {Q} 1 a.jpg", f"2 {Q} 1 b.jpg"])),
    Case("convert-unknown-output-format", lambda w, t: ["convert", f"{t}/a.json", f"{t}/o.xyz"],
         2, ("{t}/o.xyz", "--to"), setup=lambda w, t: cams_json(t / "a.json", ["x", "y"])),
    Case("convert-parent-is-file", lambda w, t: ["convert", f"{t}/a.json", f"{t}/f/o.json"], 2,
         ("{t}/f", "is a file"),
         setup=lambda w, t: (cams_json(t / "a.json", ["x", "y"]), (t / "f").write_text("x"))),
    Case("convert-colmap-non-unit-quaternion",
         lambda w, t: ["convert", f"{t}/model", f"{t}/o.json"], 2,
         ("{t}/model/images.txt:3", "IMAGE_ID 2", "not a unit quaternion"), absent=("o.json",),
         setup=lambda w, t: colmap(t / "model", [f"1 {Q} 1 a.jpg", "2 2 0 0 0 0 0 1 1 b.jpg"])),
    Case("convert-colmap-duplicate-image-id",
         lambda w, t: ["convert", f"{t}/model", f"{t}/o.json"], 2,
         ("{t}/model/images.txt:3", "IMAGE_ID 1 appears twice"), absent=("o.json",),
         setup=lambda w, t: colmap(t / "model", [f"1 {Q} 1 a.jpg", f"1 {Q} 1 b.jpg"])),
    Case("convert-colmap-duplicate-name",
         lambda w, t: ["convert", f"{t}/model", f"{t}/o.json"], 2,
         ("{t}/model/images.txt:3", "'a.jpg' appears twice"), absent=("o.json",),
         setup=lambda w, t: colmap(t / "model", [f"1 {Q} 1 a.jpg", f"2 {Q} 1 a.jpg"])),
    Case("convert-npz-corrupt", lambda w, t: ["convert", f"{t}/gt_cameras.npz", f"{t}/o.json"],
         2, ("{t}/gt_cameras.npz", "not a readable .npz"), absent=("o.json",),
         setup=lambda w, t: (t / "gt_cameras.npz").write_bytes(b"PK\x03\x04garbage" * 9)),
    Case("convert-npz-object-array",
         lambda w, t: ["convert", f"{t}/gt_cameras.npz", f"{t}/o.json"], 2,
         ("{t}/gt_cameras.npz", "'names'", "Python objects"), absent=("o.json",),
         setup=lambda w, t: _npz_object_names(t)),
    Case("convert-co3d-several-sequences",
         lambda w, t: ["convert", f"{t}/frame_annotations.jgz", f"{t}/o.json"], 2,
         ("{t}/frame_annotations.jgz", "--sequence", "seqA"), absent=("o.json",),
         setup=lambda w, t: _two_sequences(t)),
    Case("convert-duplicate-names-transforms",
         lambda w, t: ["convert", f"{t}/transforms.json", f"{t}/o.json"], 2,
         ("{t}/transforms.json", "a.jpg"), absent=("o.json",),
         setup=lambda w, t: (t / "transforms.json").write_text(json.dumps(
             {"fl_x": 50, "fl_y": 50, "cx": 32, "cy": 24, "w": 64, "h": 48,
              "frames": [{"file_path": "a.jpg", "transform_matrix": np.eye(4).tolist()}] * 2}))),
]


# --- score
def _score_pair(t: Path, pred_names, gt_names, nan_at=None) -> None:
    cams_json(t / "pred.json", pred_names, nan_at)
    cams_json(t / "gt.json", gt_names)


N4 = ["a.jpg", "b.jpg", "c.jpg", "d.jpg"]
SCORE = [
    Case("score-disjoint-names", lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json"], 1,
         ("0 of the 4", "{t}/gt.json", "{t}/pred.json", "names"),
         setup=lambda w, t: _score_pair(t, ["w.jpg", "x.jpg", "y.jpg", "z.jpg"], N4)),
    Case("score-one-name-matches", lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json"], 1,
         ("1 of the 4",), setup=lambda w, t: _score_pair(t, ["a.jpg", "x.jpg", "y.jpg"], N4)),
    Case("score-partial-overlap-scores-with-warning",
         lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json"], 0,
         ("missing from the prediction", "d.jpg", "RRA@15"),
         setup=lambda w, t: _score_pair(t, N4[:3], N4)),
    Case("score-nan-prediction-refused-as-help-says",
         lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json"], 2,
         ("{t}/pred.json", "b.jpg", "NaN"), setup=lambda w, t: _score_pair(t, N4, N4, nan_at=1)),
    Case("score-help-states-nan-rule", lambda w, t: ["score", "--help"], 0,
         ("NaN", "refused", "Exit status 1")),
    Case("score-json-is-folder",
         lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json", "--json", f"{t}/d"], 2,
         ("--json", "{t}/d", "is a folder"),
         setup=lambda w, t: (_score_pair(t, N4, N4), (t / "d").mkdir())),
    Case("score-json-foreign-file",
         lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json", "--json", f"{t}/r.json"], 2,
         ("--json", "{t}/r.json", "never replaced"),
         setup=lambda w, t: (_score_pair(t, N4, N4), (t / "r.json").write_text("{}"))),
    Case("score-json-is-input",
         lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json", "--json", f"{t}/gt.json"], 2,
         ("--json", "{t}/gt.json", "is an input"), setup=lambda w, t: _score_pair(t, N4, N4)),
    Case("score-missing-ground-truth", lambda w, t: ["score", f"{t}/pred.json", f"{t}/no.json"],
         2, ("{t}/no.json",), setup=lambda w, t: cams_json(t / "pred.json", N4)),
    Case("score-json-written", lambda w, t: ["score", f"{t}/pred.json", f"{t}/gt.json",
                                             "--json", f"{t}/r.json"], 0, ("{t}/r.json",),
         out="r.json", setup=lambda w, t: _score_pair(t, N4, N4)),
]


# --- train
def _train(w: World, t: Path, *extra: str, out: str = "run") -> list[str]:
    return ["train", "--preset", "tiny", "--data", S(w), "--out", f"{t}/{out}",
            "--set", f"feature_cache_dir={w.cache}", *extra]


def _run_copy(w: World, t: Path) -> None:
    copy(w.run, t / "run")


def _check_step(step: int, lr: float | None = None):
    def check(w, t, text):
        from quacamfm.training import load_config, read_checkpoint

        assert read_checkpoint(t / "run")["step"] == step
        if lr is not None:
            assert load_config(t / "run" / "config.json").optim.lr == lr
    return check


TRAIN = [
    Case("loss3-train-out-finished-run", lambda w, t: _train(w, t), 2,
         ("{t}/run", "already holds a run", "--resume", "--overwrite"), setup=_run_copy),
    Case("train-out-finished-run-overwrite", lambda w, t: _train(w, t, "--steps", "2",
                                                                 "--overwrite"), 0,
         ("precision",), out="run", setup=_run_copy, check=_check_step(2)),
    Case("train-out-is-file", lambda w, t: _train(w, t, out="f"), 2, ("{t}/f", "is a file"),
         setup=lambda w, t: (t / "f").write_text("x")),
    Case("train-unknown-method-before-cache",
         lambda w, t: ["train", "--preset", "tiny", "--data", S(w), "--out", f"{t}/run",
                       "--method", "bogus", "--set", f"feature_cache_dir={t}/cache"], 2,
         ("'bogus'", "--method", "quacamfm"), absent=("cache", "run/config.json")),
    Case("train-set-lr-not-a-number", lambda w, t: _train(w, t, "--set", "optim.lr=abc"), 2,
         ("optim.lr", "abc"), absent=("run",)),
    Case("train-set-images-per-batch-below-limit",
         lambda w, t: _train(w, t, "--set", "data.images_per_batch=1"), 2,
         ("images_per_batch", "1", "n_range"), absent=("run",)),
    Case("train-set-unknown-key", lambda w, t: _train(w, t, "--set", "optim.nope=1"), 2,
         ("optim.nope",), absent=("run",)),
    Case("train-set-not-key-value", lambda w, t: _train(w, t, "--set", "optim.lr"), 2,
         ("optim.lr", "key=value"), absent=("run",)),
    Case("train-resume-changed-config-refused",
         lambda w, t: ["train", "--out", f"{t}/run", "--resume", "--set", "optim.lr=0.01",
                       "--seed", "3"], 2,
         ("{t}/run/config.json", "optim.lr", "seed", "--allow-config-change"), setup=_run_copy),
    Case("train-resume-changed-config-allowed",
         lambda w, t: ["train", "--out", f"{t}/run", "--resume", "--steps", "4", "--set",
                       "optim.lr=0.002", "--allow-config-change"], 0, ("step 3 -> 4",),
         out="run", setup=_run_copy, check=_check_step(4, lr=0.002)),
    Case("train-resume-nothing", lambda w, t: ["train", "--out", f"{t}/run", "--resume"], 2,
         ("{t}/run/config.json", "nothing to resume")),
    Case("train-resume-and-overwrite",
         lambda w, t: ["train", "--out", f"{t}/run", "--resume", "--overwrite"], 2,
         ("--resume", "--overwrite"), setup=_run_copy),
    Case("train-data-missing",
         lambda w, t: ["train", "--preset", "tiny", "--data", f"{t}/nope", "--out", f"{t}/run"],
         2, ("{t}/nope",)),
    Case("train-empty-dataset", lambda w, t: _train(w, t, "--set", "data.min_frames=100"), 2,
         ("no training sequences", "min_frames=100")),
    Case("train-out-inside-data",
         lambda w, t: ["train", "--preset", "tiny", "--data", S(w), "--out", f"{w.synth}/run"],
         2, ("inside the input",)),
    Case("train-precision-auto-is-said",
         lambda w, t: _train(w, t, "--steps", "1", "--set", "optim.amp=auto"), 0,
         ("precision", "optim.amp=auto"), out="run"),
    Case("train-unwritable-parent",
         lambda w, t: ["train", "--preset", "tiny", "--data", S(w), "--out",
                       f"{os.path.realpath(t)}/perm/ro/run"], 2, ("perm/ro", "not writable"),
         setup=lambda w, t: readonly_dir(t), unprivileged=True),
]


# --- export
def _two_exports_load(w: World, t: Path, text: str) -> None:
    from quacamfm.training import load_checkpoint, load_config

    d = t / "d"
    assert sorted(p.name for p in d.iterdir()) == ["a.pt", "b.pt"]  # no shared config.json
    # a config.json beside a file (as older exports wrote) never overrides the file's own
    shutil.copy(w.run_b / "config.json", d / "config.json")
    _, cfg_a = load_checkpoint(d / "a.pt", build_backbone=False)
    _, cfg_b = load_checkpoint(d / "b.pt", build_backbone=False)
    assert cfg_a.model == load_config(w.run / "config.json").model
    assert cfg_b.model == load_config(w.run_b / "config.json").model
    assert cfg_a.model.d_model != cfg_b.model.d_model


EXPORT = [
    Case("loss4-two-exports-into-one-folder-both-load",
         lambda w, t: ["export", str(w.run_b), f"{t}/d/b.pt"], 0, ("{t}/d/b.pt",), out="d",
         setup=lambda w, t: main(["export", str(w.run), f"{t}/d/a.pt"]),
         check=_two_exports_load),
    Case("export-out-is-folder", lambda w, t: ["export", str(w.run), f"{t}/d"], 2,
         ("{t}/d", "is a folder"), setup=lambda w, t: (t / "d").mkdir()),
    Case("export-out-is-the-source",
         lambda w, t: ["export", f"{t}/run", f"{t}/run/checkpoint.pt"], 2,
         ("{t}/run/checkpoint.pt", "is an input"), setup=_run_copy),
    Case("export-out-is-a-foreign-file",
         lambda w, t: ["export", f"{t}/run", f"{t}/run/config.json"], 2,
         ("{t}/run/config.json", "never replaced"), setup=_run_copy),
    Case("export-again-replaces-the-earlier-export",
         lambda w, t: ["export", str(w.run), f"{t}/m.pt", "--float32"], 0, ("{t}/m.pt",),
         out="m.pt", setup=lambda w, t: copy(w.model, t / "m.pt")),
    Case("export-missing-run", lambda w, t: ["export", f"{t}/nope", f"{t}/m.pt"], 2,
         ("{t}/nope", "checkpoint not found"), absent=("m.pt",)),
    Case("export-corrupt-checkpoint", lambda w, t: ["export", f"{t}/bad.pt", f"{t}/m.pt"], 2,
         ("{t}/bad.pt",), absent=("m.pt",),
         setup=lambda w, t: (t / "bad.pt").write_bytes(b"\x80\x04not a checkpoint")),
]


# --- eval
def _eval(w: World, t: Path, *extra: str) -> list[str]:
    return ["eval", "--method", "oracle", "--data", f"synthetic:{w.synth}:all", *extra]


EVAL = [
    Case("eval-frames-longer-than-sequences",
         lambda w, t: _eval(w, t, "--frames", "50", "--out", f"{t}/ev"), 2,
         ("--frames 50", "the longest has 12 frames", "--min-frames")),
    Case("eval-bad-data-spec",
         lambda w, t: ["eval", "--method", "oracle", "--data", "bogus:x", "--out", f"{t}/ev"],
         2, ("bogus",)),
    Case("eval-data-missing",
         lambda w, t: ["eval", "--method", "oracle", "--data", f"synthetic:{t}/nope",
                       "--out", f"{t}/ev"], 2, ("{t}/nope",)),
    Case("eval-no-method", lambda w, t: ["eval", "--data", f"synthetic:{w.synth}",
                                         "--out", f"{t}/ev"], 2, ("--method",)),
    Case("eval-out-is-file", lambda w, t: _eval(w, t, "--out", f"{t}/f"), 2,
         ("{t}/f", "is a file"), setup=lambda w, t: (t / "f").write_text("x")),
    Case("eval-out-is-a-training-run", lambda w, t: _eval(w, t, "--out", f"{t}/run"), 2,
         ("{t}/run/metrics.csv", "never replaced"), setup=_run_copy),
    Case("eval-out-is-the-data", lambda w, t: _eval(w, t, "--out", str(w.synth)), 2,
         ("is an input",)),
    Case("eval-report-into-its-input",
         lambda w, t: ["eval", "report", f"{t}/ev", "--out", f"{t}/ev"], 2,
         ("{t}/ev", "is an input"), setup=lambda w, t: (t / "ev").mkdir()),
    Case("eval-unknown-method",
         lambda w, t: ["eval", "--method", "bogus", "--data", f"synthetic:{w.synth}",
                       "--out", f"{t}/ev"], 2, ("bogus",)),
    Case("eval-focal-guess-on-synthetic-data",
         lambda w, t: _eval(w, t, "--focal-guess", "1.2", "--out", f"{t}/ev"), 2,
         ("--focal-guess", "photos:FOLDER")),
    Case("eval-focal-guess-not-positive",
         lambda w, t: ["eval", "--method", "oracle", "--data", f"photos:{w.photos}", "--frames",
                       "3", "--focal-guess", "-1", "--out", f"{t}/ev"], 2,
         ("focal_guess must be > 0", "-1")),
    Case("eval-focal-guess-on-photos",
         lambda w, t: ["eval", "--method", "oracle", "--data", f"photos:{w.photos}", "--frames",
                       "3", "--focal-guess", "0.8", "--no-plots", "--out", f"{t}/ev"], 0,
         ("metrics.json",), out="ev"),
    Case("eval-oracle-writes-report", lambda w, t: _eval(w, t, "--frames", "3", "--out",
                                                         f"{t}/ev", "--no-plots"), 0,
         ("metrics.json",), out="ev"),
]


# --- bench
def _bench(*extra: str) -> list[str]:
    return ["bench", "--method", "oracle", "--frames", "3", "--repeats", "1", *extra]


BENCH = [
    Case("bench-out-is-file-checked-first", lambda w, t: _bench("--out", f"{t}/f"), 2,
         ("{t}/f", "is a file"), setup=lambda w, t: (t / "f").write_text("x")),
    Case("bench-out-foreign-bench-md", lambda w, t: _bench("--out", f"{t}/o"), 2,
         ("{t}/o/bench.md", "never replaced"),
         setup=lambda w, t: ((t / "o").mkdir(), (t / "o" / "bench.md").write_text("mine"))),
    Case("bench-no-method", lambda w, t: ["bench", "--frames", "3"], 2, ("--method",)),
    Case("bench-unknown-method", lambda w, t: ["bench", "--method", "bogus", "--frames", "3"],
         2, ("bogus",)),
    Case("bench-bad-frames", lambda w, t: ["bench", "--method", "oracle", "--frames", "x3"], 2,
         ("x3",)),
    Case("bench-unwritable-out",
         lambda w, t: _bench("--out", f"{os.path.realpath(t)}/perm/ro/b"), 2,
         ("perm/ro", "not writable"), setup=lambda w, t: readonly_dir(t), unprivileged=True),
    Case("bench-writes-into-folder-keeping-other-files", lambda w, t: _bench("--out", f"{t}/o"),
         0, ("{t}/o/bench.json",), out="o", setup=lambda w, t: _foreign(t, "o"),
         check=_kept("o")),
]


# --- predict
def _predict(w: World, src: str, out: str, *extra: str) -> list[str]:
    return ["predict", src, "--out", out, "--checkpoint", str(w.run), "--steps", "2",
            "--no-progress", *extra]


def _earlier_export(w: World, t: Path) -> None:
    copy(w.export, t / "exp")
    (t / "exp" / "notes.txt").write_text("mine")
    (t / "exp" / "figures" / "my_plot.png").write_bytes(b"mine")


def _export_replaced_foreign_kept(w: World, t: Path, text: str) -> None:
    exp = t / "exp"
    assert (exp / "notes.txt").read_text() == "mine"
    assert (exp / "figures" / "my_plot.png").read_bytes() == b"mine"
    facts = json.loads((exp / "prediction.json").read_text())
    assert facts["seed"] == 7  # the new export
    assert all((exp / f).is_file() for f in facts["written"])


def _npz_for_some(t: Path) -> None:
    """photos p0..p2 with gt_cameras.npz (named) for p0 and p1 only."""
    from scipy.spatial.transform import Rotation

    photos(t / "ph", 3)
    R = Rotation.random(2, random_state=0).as_matrix()
    np.savez(t / "ph" / "gt_cameras.npz", gtR=R, gtT=np.random.default_rng(0).normal(size=(2, 3)),
             gtFL=np.full((2, 2), 2.0), names=np.array(["p0.jpg", "p1.jpg"]))


def _scored_two(w: World, t: Path, text: str) -> None:
    sc = json.loads((t / "out" / "score.json").read_text())
    res = next(iter(sc["methods"].values()))
    assert res["num_gt"] == 2 and res["num_matched"] == 2 and res["unknown"] == ["p2.jpg"]
    assert len(json.loads((t / "out" / "prediction.json").read_text())["names"]) == 3


def _dup_photos(t: Path) -> None:
    photos(t / "ph", 2)
    shutil.copy(t / "ph" / "p0.jpg", t / "ph" / "p0_copy.jpg")


def _spaced(t: Path) -> None:
    photos(t / "ph", 2)
    shutil.move(t / "ph" / "p1.jpg", t / "ph" / "p 1.jpg")


def _readonly_out(w: World, t: Path) -> None:
    base, _ = readonly_dir(t)
    copy(w.photos, base / "ph")
    copy(w.run, base / "run")
    for p in (base / "ph").rglob("*"):
        os.chmod(p, 0o755 if p.is_dir() else 0o644)


def _ro_kept(w, t, text):
    ro = Path(os.path.realpath(t)) / "perm" / "ro"
    assert ro.is_dir() and stat.S_IMODE(ro.stat().st_mode) == 0o555 and not any(ro.iterdir())


PREDICT = [
    Case("loss1-predict-out-is-the-photo-folder",
         lambda w, t: _predict(w, f"{t}/ph", f"{t}/ph", "--overwrite"), 2,
         ("{t}/ph", "is an input"), setup=lambda w, t: copy(w.photos, t / "ph")),
    Case("loss1-predict-out-is-a-parent-of-the-photos",
         lambda w, t: _predict(w, f"{t}/scene/ph", f"{t}/scene", "--overwrite"), 2,
         ("{t}/scene", "contains the input"), setup=lambda w, t: copy(w.photos, t / "scene/ph")),
    Case("loss1-predict-out-inside-the-photos",
         lambda w, t: _predict(w, f"{t}/ph", f"{t}/ph/images/out"), 2,
         ("{t}/ph/images/out", "inside the input"), setup=lambda w, t: copy(w.photos, t / "ph")),
    Case("loss1-predict-out-holds-the-ground-truth",
         lambda w, t: _predict(w, f"{t}/ph/images", f"{t}/ph", "--overwrite"), 2,
         ("{t}/ph", "contains the input"), setup=lambda w, t: copy(w.photos, t / "ph")),
    Case("loss2-predict-into-earlier-export-keeps-foreign-files",
         lambda w, t: _predict(w, str(w.photos), f"{t}/exp", "--seed", "7"), 0,
         ("{t}/exp",), out="exp", setup=_earlier_export, check=_export_replaced_foreign_kept),
    Case("loss2-predict-never-replaces-a-foreign-transforms-json",
         lambda w, t: _predict(w, str(w.photos), f"{t}/o", "--overwrite"), 2,
         ("{t}/o/transforms.json", "never replaced"),
         setup=lambda w, t: ((t / "o").mkdir(), (t / "o" / "transforms.json").write_text("{}"))),
    Case("loss2-predict-foreign-non-empty-folder",
         lambda w, t: _predict(w, str(w.photos), f"{t}/out"), 2,
         ("{t}/out", "not empty", "--overwrite"), setup=lambda w, t: _foreign(t)),
    Case("loss2-predict-overwrite-writes-beside-foreign-files",
         lambda w, t: _predict(w, str(w.photos), f"{t}/out", "--overwrite"), 0, ("{t}/out",),
         out="out", setup=lambda w, t: _foreign(t), check=_kept()),
    Case("loss5-predict-read-only-empty-out-kept",
         lambda w, t: ["predict", f"{os.path.realpath(t)}/perm/ph", "--out",
                       f"{os.path.realpath(t)}/perm/ro", "--checkpoint",
                       f"{os.path.realpath(t)}/perm/run", "--steps", "2", "--no-progress"], 2,
         ("perm/ro", "not writable"), setup=_readonly_out, unprivileged=True, check=_ro_kept),
    Case("predict-photo-file-as-folder",
         lambda w, t: _predict(w, f"{w.photos}/images/frame000001.jpg", f"{t}/out"), 2,
         ("frame000001.jpg", "is a file, not a folder"), absent=("out",)),
    Case("predict-missing-folder", lambda w, t: _predict(w, f"{t}/nope", f"{t}/out"), 2,
         ("{t}/nope", "not found"), absent=("out",)),
    Case("predict-1x1-photo", lambda w, t: _predict(w, f"{t}/ph", f"{t}/out"), 2,
         ("{t}/ph/p_tiny.png", "1 x 1", "at least 8"), absent=("out",),
         setup=lambda w, t: (photos(t / "ph", 2), Image.new("RGB", (1, 1)).save(
             t / "ph" / "p_tiny.png"))),
    Case("predict-decompression-bomb", lambda w, t: _predict(w, f"{t}/ph", f"{t}/out"), 2,
         ("{t}/ph/p_huge.png", "20000 x 10000", "Mpx"), absent=("out",),
         setup=lambda w, t: (photos(t / "ph", 2), png_header_only(t / "ph" / "p_huge.png",
                                                                  20000, 10000))),
    Case("predict-identical-photos-warn",
         lambda w, t: _predict(w, f"{t}/ph", f"{t}/out"), 0,
         ("{t}/ph/p0.jpg", "{t}/ph/p0_copy.jpg", "identical"), out="out",
         setup=lambda w, t: _dup_photos(t)),
    Case("predict-extra-photo-beside-gt-npz",
         lambda w, t: _predict(w, f"{t}/ph", f"{t}/out"), 0,
         ("{t}/ph/gt_cameras.npz", "p2.jpg", "not scored"), out="out",
         setup=lambda w, t: _npz_for_some(t), check=_scored_two),
    Case("predict-corrupt-gt-npz", lambda w, t: _predict(w, f"{t}/ph", f"{t}/out"), 2,
         ("{t}/ph/gt_cameras.npz", "not a readable .npz"), absent=("out",),
         setup=lambda w, t: (photos(t / "ph", 2),
                             (t / "ph" / "gt_cameras.npz").write_bytes(b"garbage" * 10))),
    Case("predict-name-with-space", lambda w, t: _predict(w, f"{t}/ph", f"{t}/out"), 0,
         ("p 1.jpg", "colmap/ is not written"), out="out", setup=lambda w, t: _spaced(t),
         check=lambda w, t, s: ((t / "out/transforms.json").is_file(),
                                not (t / "out/colmap").exists())),
    Case("predict-missing-checkpoint",
         lambda w, t: ["predict", str(w.photos), "--out", f"{t}/out", "--checkpoint",
                       f"{t}/nope.pt"], 2, ("{t}/nope.pt",), absent=("out",)),
    Case("predict-out-is-file", lambda w, t: _predict(w, str(w.photos), f"{t}/f"), 2,
         ("{t}/f", "not a directory"), setup=lambda w, t: (t / "f").write_text("x")),
    Case("predict-zero-hypotheses", lambda w, t: _predict(w, str(w.photos), f"{t}/out", "-K",
                                                          "0"), 2, ("--hypotheses", "0"),
         absent=("out",)),
    Case("predict-out-holds-the-checkpoint",
         lambda w, t: ["predict", str(w.photos), "--out", f"{t}/run", "--checkpoint",
                       f"{t}/run/checkpoint.pt", "--overwrite"], 2,
         ("{t}/run", "contains the input"), setup=_run_copy),
]


# --- demo
def _demo(*extra: str) -> list[str]:
    return ["demo", "--no-progress", *extra]


DEMO = [
    Case("demo-zero-sequences",
         lambda w, t: _demo("--out", f"{t}/d", "--sequences", "0", "--checkpoint", str(w.run)),
         2, ("num_sequences", "0"), absent=("d",)),
    Case("demo-one-frame",
         lambda w, t: _demo("--out", f"{t}/d", "--frames", "1", "--checkpoint", str(w.run)), 2,
         ("num_frames", "1"), absent=("d",)),
    Case("demo-missing-checkpoint",
         lambda w, t: _demo("--out", f"{t}/d", "--checkpoint", f"{t}/nope"), 2, ("{t}/nope",),
         absent=("d",)),
    Case("demo-out-is-file", lambda w, t: _demo("--out", f"{t}/f", "--checkpoint", str(w.run)),
         2, ("{t}/f",), setup=lambda w, t: (t / "f").write_text("x")),
    Case("demo-photos-file-as-folder",
         lambda w, t: _demo("--out", f"{t}/d", "--photos", f"{w.photos}/transforms.json",
                            "--checkpoint", str(w.run)), 2,
         ("transforms.json", "is a file, not a folder"), absent=("d",)),
    Case("loss1-demo-photos-out-is-the-photos",
         lambda w, t: _demo("--out", f"{t}/ph", "--photos", f"{t}/ph", "--checkpoint",
                            str(w.run), "--overwrite"), 2, ("{t}/ph", "is an input"),
         setup=lambda w, t: copy(w.photos, t / "ph")),
    Case("loss5-demo-overwrite-keeps-foreign-files",
         lambda w, t: _demo("--out", f"{t}/out", "--overwrite", "--checkpoint", str(w.run),
                            "--sequences", "1", "--frames", "3", "--steps", "1"), 0,
         ("{t}/out",), out="out", setup=lambda w, t: _foreign(t), check=_kept()),
    Case("loss2-demo-again-keeps-files-added-to-an-earlier-demo",
         lambda w, t: _demo("--out", f"{t}/out", "--checkpoint", str(w.run),
                            "--sequences", "1", "--frames", "3", "--steps", "1"), 0,
         ("{t}/out",), out="out", check=_kept(),
         setup=lambda w, t: (_foreign(t), (t / "out" / "summary.json").write_text("{}"))),
    Case("demo-photos-with-tiny-checkpoint",
         lambda w, t: _demo("--out", f"{t}/d", "--photos", str(w.photos), "--checkpoint",
                            str(w.run), "--steps", "2"), 0, ("{t}/d/viewer.html",), out="d"),
]

def _spread(w: World, *extra: str) -> list[str]:
    return ["spread", "--method", "random", "--data", f"synthetic:{w.synth}:all", "--frames", "3",
            "--max-sequences", "1", *extra]


SPREAD = [
    Case("spread-one-hypothesis", lambda w, t: _spread(w, "--hypotheses", "1"), 2,
         ("--hypotheses", ">= 2")),
    Case("spread-unknown-method",
         lambda w, t: ["spread", "--method", "bogus", "--data", f"synthetic:{w.synth}"], 2,
         ("bogus", "quacamfm methods")),
    Case("spread-missing-dataset",
         lambda w, t: ["spread", "--method", "random", "--data", f"synthetic:{t}/nope"], 2,
         ("{t}/nope",)),
    Case("spread-json-is-a-folder-checked-first",
         lambda w, t: _spread(w, "--json", f"{t}/d"), 2, ("{t}/d", "is a folder"),
         setup=lambda w, t: (t / "d").mkdir()),
    Case("spread-json-input-is-never-replaced",
         lambda w, t: _spread(w, "--json", f"{w.synth}/synth_meta.json"), 2,
         ("synth_meta.json",)),
    Case("spread-random-works", lambda w, t: _spread(w, "--json", f"{t}/s.json"), 0,
         ("spearman",), out="s.json"),
]

METHODS = [
    Case("methods-lists-the-catalog", lambda w, t: ["methods"], 0,
         ("quacamfm-guided", "consensus:METHOD", "quacamfm[colmap]")),
    Case("methods-takes-no-argument", lambda w, t: ["methods", "extra"], 2, ("extra",)),
]

GLOBAL = [
    Case("unknown-command", lambda w, t: ["frobnicate"], 2, ("frobnicate",)),
    Case("unknown-option", lambda w, t: ["predict", str(w.photos), "--out", f"{t}/o", "--nope"],
         2, ("--nope",), absent=("o",)),
]

CASES = (SYNTH + CONVERT + SCORE + TRAIN + EXPORT + EVAL + BENCH + PREDICT + DEMO + SPREAD
         + METHODS + GLOBAL)


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: usage errors and --help
            code = int(exc.code or 0)
    cap = capsys.readouterr()
    warned = "\n".join(f"warning: {r.message}" for r in rec)
    return code, cap.out + "\n" + warned, cap.err


@pytest.mark.parametrize("case", [
    pytest.param(c, marks=pytest.mark.xfail(reason=c.xfail, strict=True)) if c.xfail else c
    for c in CASES], ids=[c.id for c in CASES])
def test_bad_input(case: Case, world: World, tmp_path: Path, capsys):
    t = tmp_path
    if case.setup is not None:
        case.setup(world, t)
    capsys.readouterr()
    skip = t / case.out if case.out else None
    before_world, before_case = tree_stat(world.root), tree_hash(t, skip)
    before_synth = tree_stat(world.synth)
    argv = case.argv(world, t)
    ctx = unprivileged() if case.unprivileged else contextlib.nullcontext()
    with ctx:
        code, out, err = _run(argv, capsys)
    text = out + "\n" + err
    assert code == case.code, f"exit {code}, expected {case.code}:\n{text}"
    flat = " ".join(text.split())  # help text is wrapped
    for s in case.says:
        assert s.format(t=t) in flat, f"{s.format(t=t)!r} not in:\n{text}"
    for s in NEVER:
        assert s not in text, f"{s!r} reached the user:\n{text}"
    if code == 2 and case.argv(world, t)[0] != "frobnicate" and "usage:" not in err:
        assert err.startswith(f"quacamfm {argv[0]}: error: ") and err.count("\n") == 1, err
    # nothing outside the output folder changed
    assert tree_stat(world.root) == before_world
    assert tree_stat(world.synth) == before_synth
    assert tree_hash(t, skip) == before_case
    for rel in case.absent:
        assert not (t / rel).exists(), rel
    leftovers = [p.name for p in t.rglob(".*tmp*")]
    assert leftovers == [], leftovers
    if case.check is not None:
        case.check(world, t, text)


def test_table_covers_every_command_and_the_data_loss_cases():
    from quacamfm.cli.main import SUBCOMMANDS

    assert len(CASES) >= 60 and len({c.id for c in CASES}) == len(CASES)
    groups = {"synth": SYNTH, "convert": CONVERT, "score": SCORE, "train": TRAIN,
              "export": EXPORT, "eval": EVAL, "bench": BENCH, "predict": PREDICT, "demo": DEMO,
              "spread": SPREAD, "methods": METHODS}
    assert set(groups) == set(SUBCOMMANDS)
    for name, cases in groups.items():  # `methods` takes no input: its two cases suffice
        assert len(cases) >= (2 if name == "methods" else 5), name
    for k in range(1, 6):
        assert any(c.id.startswith(f"loss{k}-") for c in CASES), k


# ----------------------------------------------------------------------------- Ctrl-C
def _src_root() -> str:
    return str(Path(quacamfm.__file__).resolve().parents[1])


@pytest.mark.slow
def test_loss6_ctrl_c_during_training_saves_a_checkpoint(world: World, tmp_path: Path):
    """SIGINT to a real `quacamfm train` process: one line saying where the checkpoint is,
    exit 130, the checkpoint holds the step it names, and --resume continues from it."""
    from quacamfm.training import read_checkpoint

    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": _src_root() + os.pathsep + os.environ.get("PYTHONPATH",
                                                                               ""),
           "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "quacamfm.cli.main", "train", "--preset", "tiny", "--data",
         S(world), "--out", str(out), "--steps", "1000000", "--set",
         f"feature_cache_dir={world.cache}", "--set", "ckpt_every=1000000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 300
        metrics = out / "metrics.csv"
        while not (metrics.is_file() and len(metrics.read_text().splitlines()) >= 3):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "training did not start"
            time.sleep(0.05)
        assert not (out / "checkpoint.pt").exists()  # no periodic checkpoint yet
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    lines = [ln for ln in stdout.splitlines() if "stopped by" in ln]
    assert len(lines) == 1, stdout
    assert "SIGINT" in lines[0] and str(out / "checkpoint.pt") in lines[0]
    step = int(lines[0].split(" at step ")[1].split(";")[0])
    assert step >= 2 and read_checkpoint(out)["step"] == step
    assert main(["train", "--out", str(out), "--resume", "--steps", str(step + 1)]) == 0
    assert read_checkpoint(out)["step"] == step + 1


def test_loss6_sigterm_during_training_saves_a_checkpoint(world: World, tmp_path: Path,
                                                          capsys, monkeypatch):
    """SIGTERM delivered to this process at step 2 (a real signal, sent from inside the
    second training step so that the test does not depend on timing): exit 143, one line."""
    from quacamfm.training import read_checkpoint
    from quacamfm.training.trainer import Trainer

    real = Trainer.train_step

    def step_then_signal(self, batch):
        res = real(self, batch)
        if self.step == 1:  # the step being finished is the second
            os.kill(os.getpid(), signal.SIGTERM)
        return res

    monkeypatch.setattr(Trainer, "train_step", step_then_signal)
    out = tmp_path / "run"
    code = main(["train", "--preset", "tiny", "--data", S(world), "--out", str(out), "--steps",
                 "50", "--set", f"feature_cache_dir={world.cache}", "--set", "ckpt_every=50"])
    text = capsys.readouterr().out
    assert code == 143, text
    (line,) = [ln for ln in text.splitlines() if "stopped by" in ln]
    assert "SIGTERM at step 2" in line and str(out / "checkpoint.pt") in line
    assert read_checkpoint(out)["step"] == 2
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # handlers restored
