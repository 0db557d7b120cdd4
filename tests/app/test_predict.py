"""`quacamfm predict`: exports (COLMAP read by pycolmap, project JSON, transforms.json), scoring,
intrinsics mapping, atomic writes and bad input. Uses an untrained tiny model saved through the
training checkpoint writer and a tiny rendered synthetic photo folder."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from tiny_run import untrained_run

from quacamfm.app.assets import default_checkpoint
from quacamfm.app.demo import write_demo_sequences
from quacamfm.app.predict import predict_folder
from quacamfm.cli.main import main
from quacamfm.geometry.cameras import crop_to_original_intrinsics
from quacamfm.io import read_cameras

torch.set_num_threads(1)


def make_tiny_checkpoint(run_dir: Path, rotation_path: str = "slerp",
                         method: str = "quacamfm") -> Path:
    """Untrained tiny model written by the training checkpoint writer."""
    return untrained_run(run_dir, rotation_path=rotation_path, method=method)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    return make_tiny_checkpoint(tmp_path_factory.mktemp("ck") / "run")


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("photos")
    (d,) = write_demo_sequences(root, num_sequences=1, num_frames=4, seed=3, image_hw=(48, 64))
    return d


@pytest.fixture(scope="module")
def export(folder, ckpt, tmp_path_factory):
    out = tmp_path_factory.mktemp("exp") / "out"
    res = predict_folder(folder, out, checkpoint=ckpt, hypotheses=3, steps=3, progress=False)
    return res, out


def _c2w_centres(R, t):
    return -(R.transpose(-1, -2) @ t[..., None])[..., 0]


def test_exports_written_and_read_back(export, folder):
    res, out = export
    n = 4
    for f in ("cameras.json", "colmap/cameras.txt", "colmap/images.txt", "colmap/points3D.txt",
              "transforms.json", "viewer.html", "figures/frustums.png",
              "figures/trajectory.png", "score.json", "prediction.json"):
        assert (out / f).is_file(), f
    assert (out / "colmap" / "points3D.txt").read_text().strip().startswith("#") or \
        (out / "colmap" / "points3D.txt").read_text().strip() == ""
    # pycolmap, an independent reader, finds N images with our poses
    pycolmap = pytest.importorskip("pycolmap", reason="needs the colmap extra: "
                                   "pip install 'quacamfm[colmap]'")
    rec = pycolmap.Reconstruction(str(out / "colmap"))
    assert rec.num_images() == n
    R_exp = res.cameras.cameras.R_cam_from_world
    t_exp = res.cameras.cameras.t_cam_from_world
    for img in rec.images.values():
        i = res.names.index(img.name)
        cf = img.cam_from_world() if callable(img.cam_from_world) else img.cam_from_world
        np.testing.assert_allclose(cf.rotation.matrix(), R_exp[i].numpy(), atol=1e-6)
        np.testing.assert_allclose(np.asarray(cf.translation), t_exp[i].numpy(), atol=1e-6)
    # project JSON round trip, uncertainty (K = 3) and the stated conventions
    js = read_cameras(out / "cameras.json")
    assert js.names == res.names == sorted(p.name for p in (folder / "images").iterdir())
    torch.testing.assert_close(js.cameras.R_cam_from_world, R_exp, atol=1e-9, rtol=0)
    torch.testing.assert_close(js.cameras.t_cam_from_world, t_exp, atol=1e-9, rtol=0)
    assert js.uncertainty_deg is not None and torch.isfinite(js.uncertainty_deg).all()
    assert (js.uncertainty_deg >= 0).all() and js.uncertainty_deg.max() > 0
    raw = json.loads((out / "cameras.json").read_text())
    assert raw["conventions"]["quaternion_order"].startswith("XYZW")
    assert "not predicted" in raw["prediction"]["intrinsics"]
    # nerfstudio round trip: same cameras, file paths point at the real photos
    tj = read_cameras(out / "transforms.json")
    assert tj.names == res.names
    torch.testing.assert_close(tj.cameras.R_cam_from_world, R_exp, atol=1e-6, rtol=0)
    torch.testing.assert_close(_c2w_centres(tj.cameras.R_cam_from_world,
                                            tj.cameras.t_cam_from_world),
                               _c2w_centres(R_exp, t_exp), atol=1e-6, rtol=0)
    frames = json.loads((out / "transforms.json").read_text())["frames"]
    for fr in frames:
        assert (out / fr["file_path"]).resolve().is_file()
    # camera 0 is the reference (canonical frame)
    torch.testing.assert_close(R_exp[0], torch.eye(3, dtype=torch.float64), atol=1e-5, rtol=0)


def test_intrinsics_and_score_from_ground_truth(export, folder):
    res, out = export
    gt = read_cameras(folder / "transforms.json")
    # the exported intrinsics are the ground truth's (the model does not predict them)
    torch.testing.assert_close(res.cameras.cameras.focal_px, gt.cameras.focal_px, atol=0.5,
                               rtol=0)
    torch.testing.assert_close(res.cameras.cameras.principal_px, gt.cameras.principal_px,
                               atol=0.5, rtol=0)
    torch.testing.assert_close(res.cameras.cameras.image_hw, gt.cameras.image_hw)
    score = json.loads((out / "score.json").read_text())
    mine = score["methods"]["quacamfm"]
    assert {"posediffusion", "relpose"} <= set(mine)
    assert mine["posediffusion"]["num_pairs"] == 6
    # scoring the written file against the ground-truth file gives the same numbers
    # (the canonical frame used inside is a similarity of the ground truth's)
    from quacamfm.evaluation.score import score_files

    again = score_files(out / "cameras.json", folder / "transforms.json")
    for proto in ("posediffusion", "relpose"):
        for k, v in mine[proto]["metrics"].items():
            assert again[proto]["metrics"][k] == pytest.approx(v, abs=1e-6), (proto, k)
    pairs_a = [p["rot_err_deg"] for p in mine["posediffusion"]["pairs"]]
    pairs_b = [p["rot_err_deg"] for p in again["posediffusion"]["pairs"]]
    np.testing.assert_allclose(pairs_a, pairs_b, atol=1e-4)


def test_crop_to_original_intrinsics_hand_computed():
    # 640 x 480 photo, centre square 480 x 480 starting at x = 80, resized to 224
    f, p = crop_to_original_intrinsics(torch.tensor([[100.0, 100.0]]),
                                       torch.tensor([[112.0, 112.0]]), 224,
                                       torch.tensor([[480.0, 640.0]]))
    torch.testing.assert_close(f, torch.tensor([[100 * 480 / 224] * 2], dtype=torch.float64))
    torch.testing.assert_close(p, torch.tensor([[320.0, 240.0]], dtype=torch.float64))


def test_same_seed_same_cameras_and_two_methods(folder, ckpt, tmp_path):
    lerp = make_tiny_checkpoint(tmp_path / "lerp", rotation_path="lerp")
    out = tmp_path / "two"
    res = predict_folder(folder, out, checkpoint=ckpt, steps=2, progress=False,
                         methods=["quacamfm", f"quacamfm-lerp:{lerp}"], write_figures=False)
    assert [r.label for r in res.runs] == ["quacamfm", "quacamfm-lerp"]
    assert res.runs[0].R_traj.shape == (3, 4, 3, 3)  # steps + 1 recorded states
    html = (out / "viewer.html").read_text()
    assert '"name":"quacamfm-lerp"' in html
    res2 = predict_folder(folder, tmp_path / "again", checkpoint=ckpt, steps=2, progress=False,
                          write_figures=False)
    torch.testing.assert_close(res2.cameras.cameras.R_cam_from_world,
                               res.cameras.cameras.R_cam_from_world)
    # without --method the label is the method the checkpoint holds
    res3 = predict_folder(folder, tmp_path / "auto", checkpoint=lerp, steps=2, progress=False,
                          write_figures=False)
    assert [r.label for r in res3.runs] == ["quacamfm-lerp"]
    # naming a method the checkpoint is not: refused, nothing written
    with pytest.raises(ValueError, match="holds a 'quacamfm' model"):
        predict_folder(folder, tmp_path / "bad", checkpoint=ckpt, methods=["quacamfm-lerp"],
                       progress=False)
    assert not (tmp_path / "bad").exists()


def _leftovers(parent: Path, name: str) -> list[str]:
    return [p.name for p in parent.iterdir() if p.name.startswith(f".{name}.")]


def test_failure_during_export_leaves_out_untouched(folder, ckpt, tmp_path, monkeypatch):
    import quacamfm.app.exports as exports

    out = tmp_path / "out"
    predict_folder(folder, out, checkpoint=ckpt, steps=2, progress=False, write_figures=False)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    def boom(*a, **k):
        raise RuntimeError("interrupted while writing the viewer")

    monkeypatch.setattr(exports, "write_viewer", boom)
    with pytest.raises(RuntimeError, match="interrupted"):
        predict_folder(folder, out, checkpoint=ckpt, steps=2, seed=5, progress=False)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before
    assert _leftovers(tmp_path, "out") == []
    with pytest.raises(RuntimeError):
        predict_folder(folder, tmp_path / "fresh", checkpoint=ckpt, steps=2, progress=False)
    assert not (tmp_path / "fresh").exists() and _leftovers(tmp_path, "fresh") == []


def _photos(d: Path, n: int, size=(64, 48)) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        arr = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
        Image.fromarray(arr).save(d / f"p{i}.jpg")
    return d


def test_bad_input_clear_errors_nothing_written(ckpt, tmp_path):
    out = tmp_path / "out"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="at least 2 photos"):
        predict_folder(empty, out, checkpoint=ckpt, progress=False)
    one = _photos(tmp_path / "one", 1)
    with pytest.raises(ValueError, match="found 1"):
        predict_folder(one, out, checkpoint=ckpt, progress=False)
    with pytest.raises(FileNotFoundError, match="photo folder not found"):
        predict_folder(tmp_path / "nope", out, checkpoint=ckpt, progress=False)
    corrupt = _photos(tmp_path / "corrupt", 3)
    data = (corrupt / "p1.jpg").read_bytes()
    (corrupt / "p1.jpg").write_bytes(data[: len(data) // 2])  # truncated JPEG
    with pytest.raises(ValueError, match="p1.jpg"):
        predict_folder(corrupt, out, checkpoint=ckpt, progress=False)
    garbage = _photos(tmp_path / "garbage", 2)
    (garbage / "x.jpg").write_bytes(b"this is not a jpeg")
    with pytest.raises(ValueError, match="x.jpg"):
        predict_folder(garbage, out, checkpoint=ckpt, progress=False)
    # checkpoints: missing, not a checkpoint, none embedded
    good = _photos(tmp_path / "good", 2)
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        predict_folder(good, out, checkpoint=tmp_path / "missing.pt", progress=False)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(os.urandom(256))
    with pytest.raises(ValueError, match="junk.pt"):
        predict_folder(good, out, checkpoint=junk, progress=False)
    with pytest.raises(FileNotFoundError, match="no embedded checkpoint"):
        default_checkpoint(tmp_path / "no_assets")
    with pytest.raises(ValueError, match="hypotheses"):
        predict_folder(good, out, checkpoint=ckpt, hypotheses=0, progress=False)
    with pytest.raises(ValueError, match="--prior-scale: prior scale must be in"):
        predict_folder(good, out, checkpoint=ckpt, prior_scale=-1, progress=False)
    assert not out.exists()
    # a foreign non-empty folder is not replaced
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        predict_folder(good, foreign, checkpoint=ckpt, progress=False)
    assert [p.name for p in foreign.iterdir()] == ["keep.txt"]


def test_non_image_skipped_and_huge_photo(ckpt, tmp_path):
    d = _photos(tmp_path / "mixed", 2)
    (d / "notes.txt").write_text("not a photo")
    big = np.zeros((4000, 6000, 3), dtype=np.uint8)
    big[:, :3000, 0] = 200
    Image.fromarray(big).save(d / "p_big.jpg", quality=60)
    del big
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="notes.txt"):
        res = predict_folder(d, out, checkpoint=ckpt, steps=2, progress=False,
                             write_figures=False)
    assert res.names == ["p0.jpg", "p1.jpg", "p_big.jpg"]
    assert "score.json" not in res.files  # no ground truth in this folder
    js = read_cameras(out / "cameras.json")
    assert js.cameras.image_hw[2].tolist() == [4000.0, 6000.0]  # original size reported
    # focal guess 1.2 * max(H, W) in original pixels, principal point at the centre
    assert js.cameras.focal_px[2, 0].item() == pytest.approx(1.2 * 6000, rel=1e-3)
    assert js.cameras.principal_px[2].tolist() == pytest.approx([3000.0, 2000.0], rel=1e-3)
    assert (out / "viewer.html").stat().st_size < 200_000  # thumbnails only


def test_cli_predict(folder, ckpt, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["predict", str(folder), "--out", str(out), "--checkpoint", str(ckpt),
               "--steps", "2", "--no-progress"])
    text = capsys.readouterr().out
    assert rc == 0
    assert json.loads((out / "prediction.json").read_text())["prior_scale"] == 1.0
    # --prior-scale 0 with K = 2: both hypotheses start at the identity, so they coincide
    # and the per-camera spread is ~0 (it is large for this untrained model at scale 1); the
    # user is warned and cameras.json says that this spread is no uncertainty
    spread, facts = {}, {}
    for scale in ("0", "1"):
        o = tmp_path / f"scale{scale}"
        args = ["predict", str(folder), "--out", str(o), "--checkpoint", str(ckpt), "--method",
                "quacamfm", "--steps", "2", "--hypotheses", "2", "--prior-scale", scale,
                "--no-progress"]
        if scale == "0":
            with pytest.warns(UserWarning, match="--prior-scale 0 with 2 hypotheses"):
                assert main(args) == 0
        else:
            with warnings.catch_warnings():
                warnings.filterwarnings("error", message="--prior-scale")
                assert main(args) == 0
        assert json.loads((o / "prediction.json").read_text())["prior_scale"] == float(scale)
        js = json.loads((o / "cameras.json").read_text())
        spread[scale] = max(c["uncertainty_deg"] for c in js["cameras"])
        facts[scale] = js["prediction"]["uncertainty_deg"]
    capsys.readouterr()
    assert spread["0"] < 0.5 < 5 < spread["1"]
    assert "this spread is no uncertainty" in facts["0"]
    assert "no uncertainty" not in facts["1"]
    assert "prior draws scaled by 0" in (tmp_path / "scale0" / "viewer.html").read_text()
    assert "prior draws scaled" not in (tmp_path / "scale1" / "viewer.html").read_text()
    assert "PoseDiffusion/VGGT protocol" in text and "viewer.html" in text
    rc = main(["predict", str(tmp_path / "nothing"), "--out", str(tmp_path / "o2"),
               "--checkpoint", str(ckpt)])
    assert rc == 2
    assert "photo folder not found" in capsys.readouterr().err


def test_diffusion_trajectory_thinned_in_viewer(folder, ckpt, tmp_path):
    diff = make_tiny_checkpoint(tmp_path / "diff", method="diffusion")
    out = tmp_path / "d"
    res = predict_folder(folder, out, checkpoint=ckpt, steps=2, progress=False,
                         methods=["quacamfm", f"diffusion:{diff}"], write_figures=False)
    run = res.runs[1]
    assert run.label == "diffusion" and run.R_traj.shape[0] > 61  # T = 100 DDPM steps
    html = (out / "viewer.html").read_text()
    data = json.loads(html.split('id="viewer-data">')[1].split("</script>")[0])
    m = data["methods"][1]
    assert m["name"] == "diffusion" and len(m["times"]) == len(m["R"]) <= 61
    assert m["times"][0] == 0.0 and m["times"][-1] == 1.0
    # the last state shown is the exported prediction of that method
    C = -(run.R_export.transpose(-1, -2) @ run.t_export[..., None])[..., 0]
    np.testing.assert_allclose(m["C"][-1], C.numpy(), rtol=1e-4, atol=1e-4)
    assert "gt" in m  # ground truth aligned to this method's own prediction


def test_k_hypotheses_export_their_consensus_or_medoid(export, folder, ckpt, tmp_path):
    from quacamfm.data.photos import PhotoFolder
    from quacamfm.inference.consensus import consensus_pose
    from quacamfm.inference.uncertainty import hypothesis_uncertainty
    from quacamfm.methods import build_predictor

    res, out = export  # K = 3, default aggregate
    run = res.runs[0]
    assert run.selection == "consensus"
    # the K hypotheses of the plain method, same seed: what the export aggregated
    plain = build_predictor("quacamfm", default_checkpoint=ckpt, steps=3)
    item = PhotoFolder(folder, image_size=plain.image_size)[0]
    hyp = plain.predict(item, 3, torch.Generator().manual_seed(0))
    R_k = hyp.R_cam_from_world.double()
    c = consensus_pose(R_k, hyp.t_cam_from_world.double())
    R0 = c.R_cam_from_world[0]
    # exported = the consensus re-expressed with camera 0 as the world frame
    np.testing.assert_allclose(run.R_export.numpy(), (c.R_cam_from_world @ R0.T).numpy(),
                               atol=1e-5)
    np.testing.assert_allclose(run.R_export[0].numpy(), np.eye(3), atol=1e-9)
    np.testing.assert_allclose(run.t_export[0].numpy(), 0.0, atol=1e-9)
    rel = lambda R: R[:, None] @ R[None].transpose(-1, -2)  # noqa: E731
    np.testing.assert_allclose(rel(run.R_export).numpy(), rel(c.R_cam_from_world).numpy(),
                               atol=1e-5)
    np.testing.assert_allclose(res.cameras.cameras.R_cam_from_world.numpy(),
                               run.R_export.numpy(), atol=1e-6)
    facts = json.loads((out / "prediction.json").read_text())
    assert facts["aggregate"] == "consensus" and facts["methods"][0]["selection"] == "consensus"
    assert "consensus" in json.loads((out / "cameras.json").read_text())["prediction"]["selection"]
    res_m = predict_folder(folder, tmp_path / "m", checkpoint=ckpt, hypotheses=3, steps=3,
                           progress=False, aggregate="medoid", write_figures=False)
    rm = res_m.runs[0]
    assert rm.selection == "medoid"
    medoid, spread = hypothesis_uncertainty(R_k)
    np.testing.assert_allclose(rm.R_export.numpy(), R_k[medoid].numpy(), atol=1e-5)
    np.testing.assert_allclose(rm.spread_deg.numpy(), spread.numpy(), atol=1e-3)
    np.testing.assert_allclose(run.spread_deg.numpy(), spread.numpy(), atol=1e-3)
    with pytest.raises(ValueError, match="--aggregate must be one of"):
        predict_folder(folder, tmp_path / "x", checkpoint=ckpt, hypotheses=3, progress=False,
                       aggregate="mean")
    assert not (tmp_path / "x").exists()
