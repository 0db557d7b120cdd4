"""Tests of quacamfm.data.datasets: one build_dataset and one synthetic-category rule for train
and eval."""

from __future__ import annotations

import json

import pytest

from quacamfm.data.datasets import (
    DatasetSpec,
    build_dataset,
    items_per_category,
    parse_dataset_spec,
    synthetic_categories,
)
from quacamfm.data.synthetic.shapes import SEEN_CATEGORIES, UNSEEN_CATEGORIES
from quacamfm.training import apply_overrides, get_preset
from quacamfm.training.trainer import build_train_dataset


def _meta(root):
    return json.loads((root / "synth_meta.json").read_text())


def test_train_and_test_splits_use_the_same_categories(synth_root):
    meta = _meta(synth_root)
    train = build_dataset(f"synthetic:{synth_root}", "train", (3, 4), load_images=False,
                          min_frames=5)
    test = build_dataset(f"synthetic:{synth_root}", "test", 3, load_images=False)
    seen = set(meta["seen_categories"])
    assert {c for c, _ in train.sequences} == seen
    assert {c for c, _ in test.sequences} == seen
    # disjoint sequences, each in the split the generator assigned it to
    assert not set(train.sequences) & set(test.sequences)
    assert all(s in meta["splits"][c]["train"] for c, s in train.sequences)
    assert all(s in meta["splits"][c]["test"] for c, s in test.sequences)


def test_trainer_builds_the_train_split_of_the_data_layer(synth_root):
    cfg = apply_overrides(get_preset("tiny"), {"data.root": str(synth_root)})
    ds = build_train_dataset(cfg, load_images=False)
    ref = build_dataset(DatasetSpec("synthetic", synth_root), "train", tuple(cfg.data.n_range),
                        image_size=cfg.model.image_size, load_images=False, seed=cfg.seed,
                        subset=cfg.data.subset, crop=cfg.data.crop,
                        min_frames=cfg.data.min_frames)
    assert ds.sequences == ref.sequences and len(ds) > 0
    assert ds[0]["frame_keys"] == ref[0]["frame_keys"]


def test_synthetic_categories_from_meta_and_without_it(synth_root, tmp_path):
    meta = _meta(synth_root)
    assert synthetic_categories(synth_root) == meta["seen_categories"]
    assert synthetic_categories(synth_root, "unseen") == meta["unseen_categories"]
    assert synthetic_categories(synth_root, "ALL") == sorted(
        meta["seen_categories"] + meta["unseen_categories"])
    assert synthetic_categories(synth_root, ["synth_mug"]) == ["synth_mug"]
    # a copy without synth_meta.json: the generator's lists, kept where present on disk
    bare = tmp_path / "bare"
    bare.mkdir()
    for c in meta["seen_categories"] + meta["unseen_categories"]:
        (bare / c).symlink_to(synth_root / c, target_is_directory=True)
    seen = synthetic_categories(bare, None, "train")
    assert seen == [c for c in SEEN_CATEGORIES if c in meta["seen_categories"]]
    assert set(synthetic_categories(bare, "unseen")) == set(meta["unseen_categories"])
    assert set(synthetic_categories(bare, "unseen")) <= set(UNSEEN_CATEGORIES)
    a = build_dataset(f"synthetic:{bare}", "train", (3, 4), load_images=False, min_frames=5)
    b = build_dataset(f"synthetic:{synth_root}", "train", (3, 4), load_images=False,
                      min_frames=5)
    assert a.sequences == b.sequences
    empty = tmp_path / "empty"
    empty.mkdir()
    for split in ("train", "test"):
        with pytest.raises(FileNotFoundError, match="synth_meta.json"):
            synthetic_categories(empty, None, split)


def test_bad_split_and_photo_split_are_named(synth_root, tmp_path):
    with pytest.raises(ValueError, match="split"):
        build_dataset(f"synthetic:{synth_root}", "training", 3)
    with pytest.raises(ValueError, match="only a test split"):
        build_dataset(f"photos:{tmp_path}", "train", 3)


def test_spec_round_trip(synth_root):
    spec = parse_dataset_spec(f"synthetic:{synth_root}:unseen")
    assert spec == DatasetSpec("synthetic", synth_root, "unseen")
    assert str(spec) == f"synthetic:{synth_root}:unseen"
    assert str(DatasetSpec("co3d", synth_root, ("a", "b"))) == f"co3d:{synth_root}:a,b"


def test_items_per_category():
    class _DS:
        test_tuples = [("a", "s", [0]), ("a", "s", [1]), ("b", "s", [0]), ("a", "s", [2])]

        def __len__(self):
            return 4

    assert items_per_category(_DS(), None) == [0, 1, 2, 3]
    assert items_per_category(_DS(), 1) == [0, 2]
    assert items_per_category(_DS(), 2) == [0, 1, 2]
    assert items_per_category(list(range(5)), 3) == [0, 1, 2]
    with pytest.raises(ValueError, match="max_sequences"):
        items_per_category(_DS(), 0)
