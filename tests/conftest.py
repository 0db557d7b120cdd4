"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest

from quacamfm.data.synthetic import generate_dataset


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory):
    """A `tiny` synthetic CO3D-format dataset (seed 0), generated once per test session; tests
    read it and never write into it (feature caches and runs go to their own folders)."""
    root = tmp_path_factory.mktemp("synth") / "data"
    generate_dataset(root, preset="tiny", seed=0, progress=False)
    return root
