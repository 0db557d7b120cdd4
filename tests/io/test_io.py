"""Camera file formats: hand-built fixtures, independent references (scipy, look-at by hand,
PyTorch3D NDC projection by hand), pycolmap as an external reader, round trips, bad input."""

from __future__ import annotations

import argparse
import gzip
import json
import math
import re
import warnings

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from quacamfm.cli import convert as convert_cli
from quacamfm.geometry.cameras import Cameras
from quacamfm.io import (
    NamedCameras,
    detect_format,
    read_cameras,
    read_co3d_sequence,
    read_colmap_model,
    read_pytorch3d_npz,
    read_quacamfm_json,
    read_re10k_cameras,
    write_cameras,
    write_colmap_model,
    write_quacamfm_json,
    write_re10k_cameras,
)

H, W = 480, 640
F_PIX = (500.0, 520.0)
C_PIX = (321.5, 239.25)
NAMES = ["100", "250", "400", "975"]
POINT = np.array([0.3, -0.2, 0.1])


def _normalize(v):
    return v / np.linalg.norm(v)


def _lookat_cv(center, target=(0.0, 0.0, 0.0), up=(0.0, 0.0, 1.0)):
    """Hand-made OpenCV camera at ``center`` looking at ``target`` (world +Z up).

    Returns (R_cam_from_world, t_cam_from_world, c2w_gl) where c2w_gl is built independently
    from the camera's right / up / backward vectors (OpenGL axes)."""
    center = np.asarray(center, float)
    fwd = _normalize(np.asarray(target, float) - center)  # camera +Z (OpenCV)
    right = _normalize(np.cross(fwd, np.asarray(up, float)))  # camera +X
    down = np.cross(fwd, right)  # camera +Y
    R_w_from_c = np.stack([right, down, fwd], axis=1)
    R = R_w_from_c.T
    t = -R @ center
    c2w_gl = np.eye(4)
    c2w_gl[:3, 0] = right
    c2w_gl[:3, 1] = -down  # OpenGL +Y up
    c2w_gl[:3, 2] = -fwd  # OpenGL camera looks down -Z
    c2w_gl[:3, 3] = center
    return R, t, c2w_gl


CENTERS = [(3.0, 0.5, 1.0), (0.2, 2.5, -0.7), (-2.0, -2.0, 1.5), (1.0, -3.0, 0.4)]
POSES = [_lookat_cv(c, target=(0.1, -0.1, 0.05)) for c in CENTERS]


def _known() -> NamedCameras:
    R = np.stack([p[0] for p in POSES])
    t = np.stack([p[1] for p in POSES])
    n = len(NAMES)
    focal = np.array([F_PIX] * n)
    focal[2] = (610.0, 610.0)  # one camera with other intrinsics
    principal = np.array([C_PIX] * n)
    hw = np.array([(H, W)] * n, dtype=float)
    f64 = torch.float64
    cams = Cameras(torch.tensor(R, dtype=f64), torch.tensor(t, dtype=f64),
                   torch.tensor(focal, dtype=f64), torch.tensor(principal, dtype=f64),
                   torch.tensor(hw, dtype=f64))
    return NamedCameras(list(NAMES), cams)


def _hand_pixel(i: int, X=POINT):
    """Pixel of world point X in camera i, computed with numpy from the look-at poses."""
    R, t, _ = POSES[i]
    fx, fy = (610.0, 610.0) if i == 2 else F_PIX
    x = R @ X + t
    return np.array([fx * x[0] / x[2] + C_PIX[0], fy * x[1] / x[2] + C_PIX[1]])


def _assert_same(a: NamedCameras, b: NamedCameras, tol=1e-6):
    assert a.names == b.names
    for attr in ("R_cam_from_world", "t_cam_from_world", "focal_px", "principal_px", "image_hw"):
        x = getattr(a.cameras, attr).double()
        y = getattr(b.cameras, attr).double()
        assert torch.allclose(x, y, atol=tol, rtol=0), attr


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kw)


FORMAT_PATHS = {
    "colmap": "model",
    "transforms": "ns/transforms.json",
    "npz": "gt_cameras.npz",
    "json": "cams.json",
    "re10k": "seq.txt",
}


# ----------------------------------------------------------------------------- container
def test_named_subset_and_index_of():
    named = _known()
    assert named.index_of("400") == 2
    sub = named.subset(["975", "100"])
    assert sub.names == ["975", "100"]
    assert torch.equal(sub.cameras.R_cam_from_world[0], named.cameras.R_cam_from_world[3])
    assert torch.equal(sub.cameras.focal_px[1], named.cameras.focal_px[0])
    with pytest.raises(KeyError, match="nope"):
        named.index_of("nope")
    with pytest.raises(ValueError, match="more than once"):
        NamedCameras(["a", "a", "b", "c"], named.cameras)
    with pytest.raises(ValueError, match="3 names but 4 cameras"):
        NamedCameras(["a", "b", "c"], named.cameras)


# ----------------------------------------------------------------------------- COLMAP
def test_colmap_text_is_wxyz_and_pinhole(tmp_path):
    named = _known()
    out = write_colmap_model(tmp_path / "m", named)
    assert sorted(p.name for p in out.iterdir()) == ["cameras.txt", "images.txt", "points3D.txt"]
    cam_lines = [ln for ln in (out / "cameras.txt").read_text().splitlines()
                 if ln and not ln.startswith("#")]
    # two distinct intrinsics -> two shared cameras
    assert len(cam_lines) == 2
    c1 = cam_lines[0].split()
    assert c1[1] == "PINHOLE" and (int(c1[2]), int(c1[3])) == (W, H)
    assert np.allclose([float(v) for v in c1[4:]], [*F_PIX, *C_PIX])
    lines = (out / "images.txt").read_text().splitlines()
    body = [ln for ln in lines if not ln.startswith("#")]
    assert len(body) == 2 * len(NAMES)
    for i, name in enumerate(NAMES):
        img, pts = body[2 * i].split(), body[2 * i + 1]
        assert pts == ""
        assert img[9] == name
        q_wxyz = np.array([float(v) for v in img[1:5]])
        ref = Rotation.from_matrix(POSES[i][0]).as_quat(scalar_first=True)
        assert min(np.abs(q_wxyz - ref).max(), np.abs(q_wxyz + ref).max()) < 1e-12
        assert np.allclose([float(v) for v in img[5:8]], POSES[i][1], atol=1e-12)
        assert int(img[8]) == (2 if i == 2 else 1)
    assert not [ln for ln in (out / "points3D.txt").read_text().splitlines()
                if ln and not ln.startswith("#")]


def test_pycolmap_reads_written_model_and_we_read_pycolmap_output(tmp_path):
    pycolmap = pytest.importorskip("pycolmap", reason="needs the colmap extra: "
                                   "pip install 'quacamfm[colmap]'")
    named = _known()
    write_colmap_model(tmp_path / "m", named)
    rec = pycolmap.Reconstruction(str(tmp_path / "m"))
    assert rec.num_images() == len(NAMES)
    for image in rec.images.values():
        i = NAMES.index(image.name)
        pose = image.cam_from_world()
        assert np.allclose(pose.rotation.matrix(), POSES[i][0], atol=1e-9)
        assert np.allclose(pose.translation, POSES[i][1], atol=1e-9)
        cam = rec.cameras[image.camera_id]
        assert (cam.width, cam.height) == (W, H)
        fx = 610.0 if i == 2 else F_PIX[0]
        assert math.isclose(cam.params[0], fx) and math.isclose(cam.params[2], C_PIX[0])
    # pycolmap 4.x writes rigs.txt / frames.txt too; our reader must accept its output
    (tmp_path / "p").mkdir()
    rec.write_text(str(tmp_path / "p"))
    back = read_colmap_model(tmp_path / "p")
    _assert_same(named.subset(back.names), back, tol=1e-9)


def test_colmap_reads_other_models_and_warns_on_distortion(tmp_path):
    d = tmp_path / "sparse" / "0"
    d.mkdir(parents=True)
    (d / "cameras.txt").write_text(
        "# comment\n"
        "1 SIMPLE_PINHOLE 100 80 90 50 40\n"
        "2 SIMPLE_RADIAL 100 80 91 51 41 0.01\n"
        "3 RADIAL 100 80 92 52 42 0.01 0.002\n"
        "4 OPENCV 100 80 93 94 53 43 0.1 0.0 0.0 0.0\n"
        "5 PINHOLE 100 80 95 96 54 44\n"
    )
    rots = Rotation.from_euler("xyz", [[10, 20, 30], [-5, 40, 2], [0, 0, 90], [1, 2, 3],
                                       [170, -20, 5]], degrees=True)
    q = rots.as_quat(scalar_first=True)
    lines = ["# IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME"]
    for k in range(5):
        qs = " ".join(map(repr, q[k].tolist()))
        lines.append(f"{k + 1} {qs} {k} {2 * k} {-k} {k + 1} im{k}.jpg")
        lines.append("1.0 2.0 -1" if k == 0 else "")
    (d / "images.txt").write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match="distortion"):
        named = read_cameras(tmp_path)
    assert named.names == [f"im{k}.jpg" for k in range(5)]
    exp_f = [(90, 90), (91, 91), (92, 92), (93, 94), (95, 96)]
    exp_c = [(50, 40), (51, 41), (52, 42), (53, 43), (54, 44)]
    assert np.allclose(named.cameras.focal_px.numpy(), exp_f)
    assert np.allclose(named.cameras.principal_px.numpy(), exp_c)
    assert np.allclose(named.cameras.image_hw.numpy(), [(80, 100)] * 5)
    assert np.allclose(named.cameras.R_cam_from_world.numpy(), rots.as_matrix(), atol=1e-12)
    assert np.allclose(named.cameras.t_cam_from_world.numpy(),
                       [(k, 2 * k, -k) for k in range(5)])


# ----------------------------------------------------------------------------- transforms.json
def test_transforms_json_from_hand_lookat(tmp_path):
    data = {
        "fl_x": F_PIX[0], "fl_y": F_PIX[1], "cx": C_PIX[0], "cy": C_PIX[1], "w": W, "h": H,
        "k1": 0.05, "p1": 0.0,
        "frames": [
            {"file_path": f"./images/{n}.png", "transform_matrix": POSES[i][2].tolist()}
            for i, n in enumerate(NAMES)
        ],
    }
    data["frames"][2].update({"fl_x": 610.0, "fl_y": 610.0})  # per-frame override
    data["frames"][3]["file_path"] = "images/975"  # no extension, no file on disk
    p = tmp_path / "transforms.json"
    p.write_text(json.dumps(data))
    with pytest.warns(UserWarning, match="distortion"):
        named = read_cameras(p)
    assert named.names == ["100.png", "250.png", "400.png", "975"]
    for i in range(4):
        assert np.allclose(named.cameras.R_cam_from_world[i].numpy(), POSES[i][0], atol=1e-12)
        assert np.allclose(named.cameras.t_cam_from_world[i].numpy(), POSES[i][1], atol=1e-12)
        uv = named.cameras[i].project(torch.tensor(POINT)[None])[0].numpy()
        assert np.allclose(uv, _hand_pixel(i), atol=1e-9)
    assert named.cameras.focal_px[2].tolist() == [610.0, 610.0]
    assert named.cameras.image_hw[0].tolist() == [H, W]


def test_transforms_json_nerf_style_angle_and_image_size_from_disk(tmp_path):
    from PIL import Image

    (tmp_path / "train").mkdir()
    Image.new("RGB", (40, 30)).save(tmp_path / "train" / "r_0.png")
    angle = 0.8
    data = {"camera_angle_x": angle,
            "frames": [{"file_path": "./train/r_0", "transform_matrix": POSES[0][2].tolist()}]}
    (tmp_path / "transforms.json").write_text(json.dumps(data))
    named = read_cameras(tmp_path)  # folder with transforms.json
    assert named.names == ["r_0.png"]
    f = 0.5 * 40 / math.tan(angle / 2)
    assert np.allclose(named.cameras.focal_px[0].numpy(), [f, f])
    assert np.allclose(named.cameras.principal_px[0].numpy(), [20, 15])
    assert named.cameras.image_hw[0].tolist() == [30, 40]


# ----------------------------------------------------------------------------- PyTorch3D npz
def _p3d_from_known():
    """gtR/gtT in PyTorch3D row-vector convention built from the OpenCV look-at poses:
    the PyTorch3D camera frame has x, y negated, and X_cam = X_world @ R + T."""
    Fm = np.diag([-1.0, -1.0, 1.0])
    gtR = np.stack([(Fm @ R).T for R, _, _ in POSES])
    gtT = np.stack([Fm @ t for _, t, _ in POSES])
    return gtR, gtT


def _p3d_hand_pixel(gtR, gtT, f_ndc, p_ndc, hw, X=POINT):
    """PyTorch3D projection by hand: NDC (+X left, +Y up) then screen pixels."""
    Xc = X @ gtR + gtT
    x_ndc = f_ndc[0] * Xc[0] / Xc[2] + p_ndc[0]
    y_ndc = f_ndc[1] * Xc[1] / Xc[2] + p_ndc[1]
    h, w = hw
    s = min(h, w) / 2
    return np.array([w / 2 - x_ndc * s, h / 2 - y_ndc * s])


def test_pytorch3d_npz_names_from_images_and_sizes(tmp_path):
    from PIL import Image

    gtR, gtT = _p3d_from_known()
    gtFL = np.array([[2.0, 2.0], [2.5, 2.5], [1.5, 1.7], [3.0, 3.0]])
    np.savez(tmp_path / "gt_cameras.npz", gtR=gtR.astype(np.float32), gtT=gtT, gtFL=gtFL)
    (tmp_path / "images").mkdir()
    for n in ["b.jpg", "a.jpg", "d.jpg", "c.jpg"]:
        Image.new("RGB", (60, 90)).save(tmp_path / "images" / n)  # W=60, H=90 portrait
    named = read_pytorch3d_npz(tmp_path / "gt_cameras.npz")
    assert named.names == ["a.jpg", "b.jpg", "c.jpg", "d.jpg"]
    assert named.cameras.image_hw.tolist() == [[90, 60]] * 4
    assert np.allclose(named.cameras.principal_px.numpy(), [[30, 45]] * 4)
    assert np.allclose(named.cameras.focal_px[:, 0].numpy(), gtFL[:, 0] * 30)
    for i in range(4):
        uv = named.cameras[i].project(torch.tensor(POINT)[None])[0].numpy()
        ref = _p3d_hand_pixel(gtR[i].astype(np.float32).astype(np.float64), gtT[i], gtFL[i],
                              (0.0, 0.0), (90, 60))
        assert np.allclose(uv, ref, atol=1e-4)  # float32 gtR in the file
        assert np.allclose(named.cameras.R_cam_from_world[i].numpy(), POSES[i][0], atol=1e-6)


def test_pytorch3d_npz_names_key_image_hw_and_square_fallback(tmp_path):
    gtR, gtT = _p3d_from_known()
    gtFL = np.full((4, 2), 2.0)
    p = tmp_path / "x.npz"
    np.savez(p, gtR=gtR, gtT=gtT, gtFL=gtFL, names=np.array(["w", "x", "y", "z"]))
    named = read_pytorch3d_npz(p, image_hw=(100, 200))
    assert named.names == ["w", "x", "y", "z"]
    assert np.allclose(named.cameras.focal_px.numpy(), 100.0)  # 2.0 * min(100, 200) / 2
    assert np.allclose(named.cameras.principal_px.numpy(), [[100, 50]] * 4)
    np.savez(p, gtR=gtR, gtT=gtT, gtFL=gtFL)
    with pytest.warns(UserWarning, match="square"):
        named = read_pytorch3d_npz(p)
    assert named.names == ["frame_0", "frame_1", "frame_2", "frame_3"]
    assert named.cameras.image_hw[0, 0] == named.cameras.image_hw[0, 1]


# ----------------------------------------------------------------------------- RealEstate10K
def test_re10k_hand_written(tmp_path):
    p = tmp_path / "abc.txt"
    rows = ["https://www.youtube.com/watch?v=xyz"]
    for i, n in enumerate(NAMES):
        R, t, _ = POSES[i]
        fx, fy = (610.0, 610.0) if i == 2 else F_PIX
        intr = [fx / W, fy / H, C_PIX[0] / W, C_PIX[1] / H, 0, 0]
        P = np.concatenate([R, t[:, None]], axis=1).reshape(-1)
        rows.append(n + " " + " ".join(f"{v:.12f}" for v in [*intr, *P]))
    p.write_text("\n".join(rows) + "\n")
    named = read_re10k_cameras(p, image_hw=(H, W))
    assert named.names == NAMES
    assert named.meta["url"].endswith("xyz")
    for i in range(4):
        uv = named.cameras[i].project(torch.tensor(POINT)[None])[0].numpy()
        assert np.allclose(uv, _hand_pixel(i), atol=1e-6)
    # writer: names with an image extension are timestamps too
    named.names = [f"{n}.png" for n in NAMES]
    write_re10k_cameras(tmp_path / "out.txt", named)
    lines = (tmp_path / "out.txt").read_text().splitlines()
    assert lines[0] == "https://www.youtube.com/watch?v=xyz"
    assert [ln.split()[0] for ln in lines[1:]] == NAMES
    assert all(len(ln.split()) == 19 for ln in lines[1:])


# ----------------------------------------------------------------------------- CO3D
def _co3d_frame(seq, num, i, f_ndc, p_ndc, hw, fmt="ndc_isotropic"):
    gtR, gtT = _p3d_from_known()
    return {
        "sequence_name": seq, "frame_number": num, "frame_timestamp": num / 30,
        "image": {"path": f"cat/{seq}/images/frame{num:06d}.jpg", "size": list(hw)},
        "viewpoint": {"R": gtR[i].tolist(), "T": gtT[i].tolist(), "focal_length": list(f_ndc),
                      "principal_point": list(p_ndc), "intrinsics_format": fmt},
    }


def test_co3d_sequence_from_frame_annotations(tmp_path):
    hw = (90, 120)
    frames = [
        _co3d_frame("seqB", 7, 1, (2.0, 2.0), (0.1, -0.05), hw),
        _co3d_frame("seqA", 3, 0, (1.0, 1.0), (0.0, 0.0), hw),
        _co3d_frame("seqB", 2, 0, (2.5, 2.4), (0.0, 0.02), hw),
        _co3d_frame("seqB", 11, 3, (1.8, 1.8), (-0.1, 0.0), hw, fmt="ndc_norm_image_bounds"),
    ]
    p = tmp_path / "frame_annotations.jgz"
    with gzip.open(p, "wt") as fh:
        json.dump(frames, fh)
    assert detect_format(p) == "co3d"
    named = read_cameras(p, sequence="seqB")
    assert named.names == ["frame000002.jpg", "frame000007.jpg", "frame000011.jpg"]
    gtR, gtT = _p3d_from_known()
    for k, (i, f, pp) in enumerate([(0, (2.5, 2.4), (0.0, 0.02)), (1, (2.0, 2.0), (0.1, -0.05))]):
        uv = named.cameras[k].project(torch.tensor(POINT)[None])[0].numpy()
        assert np.allclose(uv, _p3d_hand_pixel(gtR[i], gtT[i], f, pp, hw), atol=1e-9)
    # ndc_norm_image_bounds (CO3Dv1): x scaled by W/2, y by H/2
    assert np.allclose(named.cameras.focal_px[2].numpy(), [1.8 * 60, 1.8 * 45])
    assert np.allclose(named.cameras.principal_px[2].numpy(), [60 + 0.1 * 60, 45])
    with pytest.raises(ValueError, match="2 sequences"):
        read_co3d_sequence(p)
    with pytest.raises(ValueError, match="seqZ"):
        read_co3d_sequence(p, sequence="seqZ")


# ----------------------------------------------------------------------------- our JSON
def test_quacamfm_json_layout_and_uncertainty(tmp_path):
    named = _known()
    named.uncertainty_deg = torch.tensor([1.5, float("nan"), 3.0, 0.25], dtype=torch.float64)
    p = write_quacamfm_json(tmp_path / "c.json", named)
    raw = json.loads(p.read_text())
    assert raw["format"] == "quacamfm-cameras" and raw["version"] == 1
    conv = raw["conventions"]
    assert conv["pose"] == "cam_from_world" and conv["quaternion_order"].startswith("XYZW")
    assert "OpenCV" in conv["camera_axes"] and "pixels" in conv["units"]
    for i, cam in enumerate(raw["cameras"]):
        ref = Rotation.from_matrix(POSES[i][0]).as_quat()  # scipy: xyzw
        q = np.array(cam["q_cam_from_world_xyzw"])
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12
        assert np.allclose(cam["R_cam_from_world"], POSES[i][0], atol=1e-15)
        assert ("uncertainty_deg" in cam) == (i != 1)
    back = read_quacamfm_json(p)
    _assert_same(named, back, tol=1e-12)
    assert back.uncertainty_deg[0] == 1.5 and math.isnan(back.uncertainty_deg[1])
    # a WXYZ quaternion stored under the XYZW key is caught
    cam = raw["cameras"][0]
    cam["q_cam_from_world_xyzw"] = Rotation.from_matrix(POSES[0][0]).as_quat(
        scalar_first=True).tolist()
    p.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="'100'.*disagrees"):
        read_quacamfm_json(p)


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("src", list(FORMAT_PATHS))
@pytest.mark.parametrize("dst", list(FORMAT_PATHS))
def test_round_trip_between_formats(tmp_path, src, dst):
    named = _known()
    p1 = write_cameras(tmp_path / "a" / FORMAT_PATHS[src], named, fmt=src)
    a = read_cameras(p1, image_hw=(H, W))
    p2 = write_cameras(tmp_path / "b" / FORMAT_PATHS[dst], a)  # format from the path
    b = read_cameras(p2, image_hw=(H, W))
    assert b.meta["source_format"] == dst
    _assert_same(named, b, tol=1e-6)
    for i in range(len(NAMES)):
        uv = b.cameras[i].project(torch.tensor(POINT)[None])[0].numpy()
        assert np.allclose(uv, _hand_pixel(i), atol=1e-6)


# ----------------------------------------------------------------------------- CLI
def _cli(argv):
    parser = argparse.ArgumentParser()
    convert_cli.add_parser(parser.add_subparsers(dest="command"))
    return convert_cli.run(parser.parse_args(argv))


def test_cli_convert(tmp_path, capsys):
    named = _known()
    src = write_re10k_cameras(tmp_path / "seq.txt", named, url="u")
    assert _cli(["convert", str(src), str(tmp_path / "model"), "--image-hw", str(H), str(W)]) == 0
    out = capsys.readouterr().out
    assert "4 cameras" in out and "model" in out
    _assert_same(named, read_colmap_model(tmp_path / "model"), tol=1e-9)
    assert _cli(["convert", str(tmp_path / "model"), str(tmp_path / "o.bin"), "--to", "npz"]) == 0
    _assert_same(named, read_pytorch3d_npz(tmp_path / "o.bin"), tol=1e-9)


# ----------------------------------------------------------------------------- bad input
def test_missing_files_are_named(tmp_path):
    for p in [tmp_path / "nope.json", tmp_path / "nope.npz", tmp_path / "nodir"]:
        with pytest.raises(FileNotFoundError, match=re.escape(str(p))):
            read_cameras(p)
    with pytest.raises(FileNotFoundError, match="nope.txt"):
        read_re10k_cameras(tmp_path / "nope.txt", image_hw=(1, 1))


def test_unknown_format(tmp_path):
    p = tmp_path / "cams.xyz"
    p.write_text("hello")
    with pytest.raises(ValueError, match="unknown camera file format"):
        read_cameras(p)
    q = tmp_path / "other.json"
    q.write_text('{"a": 1}')
    with pytest.raises(ValueError, match="other.json.*neither"):
        read_cameras(q)
    with pytest.raises(ValueError, match="unknown output camera format"):
        write_cameras(tmp_path / "x.json", _known(), fmt="ply")


def test_malformed_lines_name_file_and_line(tmp_path):
    m = write_colmap_model(tmp_path / "m", _known())
    lines = (m / "images.txt").read_text().splitlines()
    idx = next(i for i, ln in enumerate(lines) if ln.startswith("2 "))
    lines[idx] = "2 0.5 0.5 abc 0.5 1 2 3 1 x.jpg"
    (m / "images.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=rf"images.txt:{idx + 1}:"):
        read_colmap_model(m)
    (m / "cameras.txt").write_text("1 FISHEYE_X 10 10 1 2 3\n")
    with pytest.raises(ValueError, match="cameras.txt:1: unsupported camera model"):
        read_colmap_model(m)
    p = write_re10k_cameras(tmp_path / "s.txt", _known())
    lines = p.read_text().splitlines()
    lines[3] = " ".join(lines[3].split()[:18])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"s.txt:4: expected 19 numbers"):
        read_re10k_cameras(p, image_hw=(H, W))
    t = tmp_path / "transforms.json"
    t.write_text('{"frames": [}')
    with pytest.raises(ValueError, match="transforms.json"):
        read_cameras(t)


def test_nan_and_non_rotation_name_the_image(tmp_path):
    named = _known()
    p = write_quacamfm_json(tmp_path / "c.json", named)
    raw = json.loads(p.read_text())
    raw["cameras"][1]["t_cam_from_world"][0] = float("nan")
    p.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match="'250'.*NaN"):
        read_quacamfm_json(p)
    r = write_re10k_cameras(tmp_path / "s.txt", named)
    lines = r.read_text().splitlines()
    tok = lines[3].split()
    tok[7] = repr(2 * float(tok[7]) + 0.5)  # break R[0, 0]
    lines[3] = " ".join(tok)
    r.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="'400'.*not a rotation"):
        read_re10k_cameras(r, image_hw=(H, W))
    gtR, gtT = _p3d_from_known()
    gtR[3] *= 1.1
    np.savez(tmp_path / "g.npz", gtR=gtR, gtT=gtT, gtFL=np.ones((4, 2)),
             names=np.array(NAMES))
    with pytest.raises(ValueError, match="g.npz.*'975'.*not a rotation"):
        _quiet(read_pytorch3d_npz, tmp_path / "g.npz", image_hw=(H, W))
    bad = Cameras(named.cameras.R_cam_from_world.clone(), named.cameras.t_cam_from_world,
                  named.cameras.focal_px, named.cameras.principal_px, named.cameras.image_hw)
    bad.R_cam_from_world[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="'100'"):
        write_colmap_model(tmp_path / "bad", NamedCameras(NAMES, bad))
    assert not (tmp_path / "bad").exists()


def test_colmap_write_is_atomic_and_protects_other_folders(tmp_path):
    d = tmp_path / "photos"
    d.mkdir()
    (d / "img.jpg").write_bytes(b"x")
    with pytest.raises(ValueError, match="other files"):
        write_colmap_model(d, _known())
    assert (d / "img.jpg").exists() and not (d / "cameras.txt").exists()
    m = write_colmap_model(tmp_path / "m", _known())
    sub = _known().subset(["250"])
    write_colmap_model(m, sub)  # replacing an existing model is fine
    assert read_colmap_model(m).names == ["250"]
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []
