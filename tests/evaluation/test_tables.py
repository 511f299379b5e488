"""The reports' Markdown step table and number format (`ropedyn.evaluation.tables`)."""

from __future__ import annotations

from ropedyn.evaluation.tables import fixed, markdown_steps


def test_fixed_formats_numbers_and_none():
    assert fixed(0.12345) == "0.123"
    assert fixed(2.5, 2) == "2.50"
    assert fixed(None) == "-"


def test_markdown_steps_bolds_what_beats_the_reference():
    values = {"lld": [0.30, 0.20, None], "copy": [0.33, 0.18, 0.10]}
    lines = markdown_steps(values, [1, 2, 3], reference="copy", better="higher")
    assert lines[0] == "| step | 1 | 2 | 3 |"
    assert lines[1] == "|---|---|---|---|"
    assert lines[2] == "| `lld` | 0.300 | **0.200** | - |"
    assert lines[3] == "| `copy` | 0.330 | 0.180 | 0.100 |"
    lower = markdown_steps(values, [1, 2], reference="copy", better="lower")
    assert lower[2] == "| `lld` | **0.300** | 0.200 |"
    assert markdown_steps(values, [2])[2] == "| `lld` | 0.200 |"  # no reference: no bold
