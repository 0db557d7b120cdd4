"""quacamfm.utils: read_json (decoded content, errors that name the file and what it is) and the
permissions of atomic writes."""

from __future__ import annotations

import os
import stat

import pytest

from quacamfm.utils import atomic_write_json, atomic_write_text, read_json


def test_read_json_round_trip_and_errors(tmp_path):
    good = tmp_path / "good.json"
    atomic_write_json(good, {"a": [1, 2.5, None], "b": "é"})
    assert read_json(good) == {"a": [1, 2.5, None], "b": "é"}
    with pytest.raises(FileNotFoundError, match=r"set list not found: .*gone\.json"):
        read_json(tmp_path / "gone.json", "set list")
    bad = tmp_path / "bad.json"
    bad.write_text('{"a": ')
    with pytest.raises(ValueError, match=r"cannot parse config file .*bad\.json: not valid JSON"):
        read_json(bad, "config file")
    latin = tmp_path / "latin.json"
    latin.write_bytes(b'{"a": "\xe9"}')
    with pytest.raises(ValueError, match=r"latin\.json"):
        read_json(latin)


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    """A new file gets the umask's permissions (not mkstemp's private 0600); a replaced file
    keeps its own."""
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
        kept = tmp_path / "b.json"
        kept.write_text("{}")
        kept.chmod(0o640)
        atomic_write_json(kept, {"k": 1})
        assert stat.S_IMODE(kept.stat().st_mode) == 0o640 and '"k": 1' in kept.read_text()
        os.umask(0o077)
        atomic_write_text(tmp_path / "c.txt", "y")
        assert stat.S_IMODE((tmp_path / "c.txt").stat().st_mode) == 0o600
    finally:
        os.umask(old)
