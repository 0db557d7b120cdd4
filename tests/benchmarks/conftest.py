"""The benchmark scripts are files, not a package: each test module gets its script as a module."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

_BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, _BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def paired() -> ModuleType:
    return _load("generalisation_paired")


@pytest.fixture(scope="module")
def standing() -> ModuleType:
    return _load("generalisation_standing")
