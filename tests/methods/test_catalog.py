"""The method catalog: one entry per method, one spec syntax, checks before any work."""

from __future__ import annotations

import importlib

import pytest

import quacamfm.extras as extras
from quacamfm.cli.main import main
from quacamfm.inference.wrappers import ConsensusPredictor, MedoidPredictor
from quacamfm.methods import (
    CATALOG,
    build_predictor,
    describe_methods,
    get_method,
    learned_methods,
    parse_method_spec,
)
from quacamfm.methods.reference import OraclePredictor, RandomPredictor

EXPECTED = {"quacamfm", "quacamfm-lerp", "posereg", "diffusion", "quacamfm-guided",
            "quacamfm-sfm", "colmap", "medoid", "consensus", "ensemble", "mirrored",
            "rereferenced", "oracle", "random", "static"}


def test_every_method_is_one_catalog_entry():
    assert set(CATALOG) == EXPECTED
    assert set(learned_methods()) == {"quacamfm", "quacamfm-lerp", "posereg", "diffusion"}
    for name, spec in CATALOG.items():
        assert spec.name == name and spec.description
        if spec.learns:  # a learned method runs its own checkpoints
            assert spec.checkpoint_of == name and spec.config["method"]
    lines = describe_methods().splitlines()
    assert len(lines) == len(CATALOG)  # one line each
    for line, name in zip(lines, CATALOG):
        assert line.startswith(name)


def test_spec_syntax_labels_and_errors():
    assert parse_method_spec("random") == ("random", "random", None)
    assert parse_method_spec("R=random") == ("R", "random", None)
    assert parse_method_spec("quacamfm:runs/a") == ("quacamfm:a", "quacamfm", "runs/a")
    assert parse_method_spec("consensus:quacamfm:runs/a") == (
        "consensus:a", "consensus", "quacamfm:runs/a")
    assert parse_method_spec("quacamfm-guided:runs/a,last=5")[0] == "quacamfm-guided:a"
    with pytest.raises(ValueError, match="unknown method 'nope'.*quacamfm-guided"):
        get_method("nope")
    with pytest.raises(ValueError, match="empty method spec"):
        parse_method_spec(" ")
    with pytest.raises(ValueError, match="empty label"):
        parse_method_spec("=random")
    with pytest.raises(ValueError, match="takes no argument"):
        build_predictor("oracle:x")
    with pytest.raises(ValueError, match="needs a checkpoint"):
        build_predictor("quacamfm")
    with pytest.raises(ValueError, match="wraps another method"):
        build_predictor("medoid")
    with pytest.raises(FileNotFoundError, match="/no/such/run"):
        build_predictor("posereg:/no/such/run")


def test_wrappers_build_their_inner_method():
    p = build_predictor("consensus:medoid:random")
    assert isinstance(p, ConsensusPredictor) and isinstance(p.inner, MedoidPredictor)
    assert isinstance(p.inner.inner, RandomPredictor)
    assert p.name == "consensus:medoid:random" and p.config["spec"] == "consensus:medoid:random"
    assert isinstance(build_predictor("Truth=oracle"), OraclePredictor)
    assert build_predictor("Truth=oracle").name == "Truth"


def test_missing_extra_is_named_before_any_work(monkeypatch, tmp_path):
    real = importlib.import_module

    def no_cv2(name, *a, **k):
        if name == "cv2":
            raise ImportError("No module named 'cv2'")
        return real(name, *a, **k)

    monkeypatch.setattr(extras.importlib, "import_module", no_cv2)
    # the checkpoint does not even exist: the extra is checked first (the guided flow needs
    # OpenCV only for its OpenCV SIFT path)
    with pytest.raises(extras.MissingExtraError,
                       match=r'quacamfm-guided.*pip install "quacamfm\[guidance\]"'):
        build_predictor(f"quacamfm-guided:{tmp_path / 'missing'},matcher=opencv-sift")


def test_cli_lists_the_catalog(capsys):
    assert main(["methods"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in EXPECTED)
    assert "quacamfm[colmap]" in out and "quacamfm[guidance]" in out
