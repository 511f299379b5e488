"""`ropedyn info`: summary numbers, text and JSON output, and errors."""

from __future__ import annotations

import json

import pytest

from ropedyn.cli import main
from ropedyn.data import save_dataset, summarise


def test_summary_numbers(make_rope):
    data = make_rope((5, 4, 7), invalid=(2, 10, 11))
    s = summarise(data)
    assert (s["frames"], s["episodes"], s["transitions"]) == (16, 3, 13)
    assert s["valid_transitions"] == 10
    assert s["valid_fraction"] == pytest.approx(10 / 13)
    assert s["episode_length"] == {"min": 4, "mean": pytest.approx(16 / 3), "max": 7}
    assert s["has_centrelines"] and s["centreline_vertices"] == 7
    assert s["has_sim_states"] and s["sim_state_size"] == 11
    assert s["seed"] == 0 and s["source"] == "simulation" and s["format_version"] == 1
    lo, hi = s["valid_action_range"]["l"]
    assert 0.01 <= lo <= hi <= 0.15
    json.dumps(s)  # plain values only


def test_summary_without_extras(make_rope):
    s = summarise(make_rope((3,), invalid=(0, 1), extras=False))
    assert s["valid_transitions"] == 0 and s["valid_fraction"] == 0.0
    assert not s["has_centrelines"] and s["camera"] is None
    assert s["valid_action_range"]["x"] is None


def test_cli_text_and_json(tmp_path, data, capsys):
    path = save_dataset(tmp_path / "d.h5", data)
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    for needle in (
        "simulation",
        "frames           9",
        "transitions      7",
        "6 of 7 transitions (85.7%)",
        "min 4 / mean 4.5 / max 5",
        "yes, 7 vertices",
        "fovy",
        "gzip",
    ):
        assert needle in text, needle
    assert main(["info", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["valid_transitions"] == 6 and out["file"] == str(path)
    assert out["camera"] == data.camera


def test_cli_errors(tmp_path, capsys):
    assert main(["info", str(tmp_path / "missing.h5")]) == 2
    assert "dataset file not found" in capsys.readouterr().err
    (tmp_path / "bad.h5").write_bytes(b"\x00" * 100)
    assert main(["info", str(tmp_path / "bad.h5")]) == 2
    assert "not a readable HDF5 file" in capsys.readouterr().err
