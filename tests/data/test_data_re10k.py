"""RealEstate10K loader: camera text files, image layouts, seeded sampling, intrinsics."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image
from scipy.spatial.transform import Rotation

from quacamfm.data.re10k import Re10kDataset, read_re10k_txt

H, W, S = 18, 32, 8


def _write_seq(root, name, n, n_images, rng, image_dir="test_images"):
    ts = [1000 * (5 + 3 * k) for k in range(n)]
    R = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_matrix()
    t = rng.normal(size=(n, 3))
    intr = np.array([0.48, 0.86, 0.51, 0.49])
    lines = ["https://www.youtube.com/watch?v=xyz"]
    order = rng.permutation(n)  # lines need not be sorted
    for k in order:
        nums = [ts[k], *intr, 0, 0, *np.concatenate([R[k], t[k][:, None]], 1).ravel()]
        lines.append(" ".join(str(v) for v in nums))
    (root / "test").mkdir(parents=True, exist_ok=True)
    (root / "test" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    if n_images:
        d = root / image_dir / name if image_dir != "beside" else root / "test" / name
        d.mkdir(parents=True, exist_ok=True)
        for k in range(n_images):
            arr = rng.integers(0, 255, size=(H, W, 3), dtype=np.uint8)
            Image.fromarray(arr).save(d / f"{ts[k]}.png")
    return {ts[k]: (R[k], t[k]) for k in range(n)}, intr


@pytest.fixture(scope="module")
def re10k(tmp_path_factory):
    root = tmp_path_factory.mktemp("re10k")
    rng = np.random.default_rng(7)
    truth = {}
    truth["seqA"], intr = _write_seq(root, "seqA", 15, 15, rng)
    truth["seqB"], _ = _write_seq(root, "seqB", 12, 5, rng)  # too few images
    truth["seqC"], _ = _write_seq(root, "seqC", 12, 0, rng)  # no images at all
    truth["seqD"], _ = _write_seq(root, "seqD", 11, 11, rng, image_dir="beside")
    return root, truth, intr


def test_reader_sorts_and_parses(re10k):
    root, truth, intr = re10k
    url, ts, K, Rt = read_re10k_txt(root / "test" / "seqA.txt")
    assert url.startswith("https://") and list(ts) == sorted(truth["seqA"])
    np.testing.assert_allclose(K[0], intr)
    R, t = truth["seqA"][int(ts[3])]
    np.testing.assert_allclose(Rt[3, :, :3], R, atol=1e-12)
    np.testing.assert_allclose(Rt[3, :, 3], t, atol=1e-12)


def test_items_match_inline_math(re10k):
    root, truth, intr = re10k
    ds = Re10kDataset(root, num_frames=10, image_size=S)
    assert ds.stats["dropped_few_frames"] == 1 and ds.stats["dropped_no_images"] == 1
    assert [s for s, _ in ds.test_tuples] == ["seqA", "seqD"]
    item = ds[0]
    assert item["images"].shape == (10, 3, S, S) and item["category"] == "re10k"
    stamps = [int(k.split("/")[-1]) for k in item["frame_keys"]]
    assert stamps == sorted(stamps)
    Rs = np.array([truth["seqA"][s][0] for s in stamps])
    ts = np.array([truth["seqA"][s][1] for s in stamps])
    Rc = Rs @ Rs[0].T
    tc = ts - np.einsum("nij,j->ni", Rc, ts[0])
    scale = np.median(np.linalg.norm(tc, axis=1))
    np.testing.assert_allclose(item["R_cam_from_world"].numpy(), Rc, atol=1e-5)
    np.testing.assert_allclose(item["t_cam_from_world"].numpy(), tc / scale, atol=1e-5)
    # intrinsics: normalised * (W, H), then centre crop (7, 0, 25, 18) resized to S
    f = intr[:2] * [W, H] * S / H
    p = (intr[2:] * [W, H] - [7, 0]) * S / H
    np.testing.assert_allclose(item["focal_px"][0].numpy(), f, rtol=1e-5)
    np.testing.assert_allclose(item["principal_px"][0].numpy(), p, rtol=1e-5)
    # the seeded draw is reproducible and depends on the seed
    assert Re10kDataset(root, num_frames=10).test_tuples == ds.test_tuples
    assert Re10kDataset(root, num_frames=10, seed=3).test_tuples != ds.test_tuples
    # pixels = centre crop of the file (no resize when S = H)
    big = Re10kDataset(root, num_frames=10, image_size=H)[0]
    arr = np.asarray(Image.open(root / "test_images" / "seqA" / f"{stamps[0]}.png"))
    np.testing.assert_allclose(big["images"][0].permute(1, 2, 0).numpy(),
                               arr[:, 7:25].astype(np.float32) / 255, atol=1e-6)
    frames = dict(ds.iter_frames())
    assert len(frames) == 20
    torch.testing.assert_close(frames[item["frame_keys"][2]], item["images"][2])


def test_test_list_and_errors(re10k, tmp_path):
    root, _, _ = re10k
    tl = tmp_path / "list.txt"
    tl.write_text("# ids\nseqD\nunknown_seq\n")
    ds = Re10kDataset(root, test_list=tl, num_frames=4)
    assert [s for s, _ in ds.test_tuples] == ["seqD"]
    assert ds.stats["missing_from_test_list"] == 1
    nolabel = Re10kDataset(root, num_frames=10, load_images=False)
    assert len(nolabel) == 4 and "images" not in nolabel[0]
    with pytest.raises(FileNotFoundError, match="nolist.txt"):
        Re10kDataset(root, test_list=tmp_path / "nolist.txt")
    with pytest.raises(FileNotFoundError, match="train"):
        Re10kDataset(root, split="train")
    bad = tmp_path / "bad" / "test"
    bad.mkdir(parents=True)
    (bad / "x.txt").write_text("url\n1 2 3\n")
    with pytest.raises(ValueError, match=r"x\.txt:2"):
        Re10kDataset(tmp_path / "bad")


def test_read_re10k_txt_rejects_like_the_io_reader(tmp_path):
    """One parser serves the dataset and ``quacamfm.io``: same checks, errors name file:line."""
    pose = "0.5 0.9 0.5 0.5 0 0 1 0 0 0 0 1 0 0 0 0 1 2"
    p = tmp_path / "s.txt"
    p.write_text(f"https://v\n30 {pose}\n\n10 {pose.replace('2', '7')}\n")
    url, ts, intr, Rt = read_re10k_txt(p)
    assert url == "https://v" and ts.tolist() == [10, 30]
    np.testing.assert_array_equal(intr[0], [0.5, 0.9, 0.5, 0.5])
    np.testing.assert_array_equal(Rt[0], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 7]])
    np.testing.assert_array_equal(Rt[1][:, 3], [0, 0, 2])
    for body, where in [(f"u\n1.5 {pose}\n", "s.txt:2: timestamp"),
                        (f"u\n7 {pose}\n07 {pose}\n", "s.txt:3: timestamp 07 appears twice"),
                        (f"u\n7 {pose.replace('0.9', 'nan')}\n", "s.txt:2"),
                        (f"7 {pose}\n8 {pose}\n", "s.txt:1: line 1 must be the video URL"),
                        ("u\n", "s.txt: no camera lines")]:
        p.write_text(body)
        with pytest.raises(ValueError, match=where):
            read_re10k_txt(p)
