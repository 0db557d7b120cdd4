"""quacamfm.utils.read_json: decoded content, and errors that name the file and what it is."""

from __future__ import annotations

import pytest

from quacamfm.utils import atomic_write_json, read_json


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
