"""docs/mission.md carries the transition table and the fault severities as generated from the code."""

from __future__ import annotations

from pathlib import Path

from mission.failsafe import CONDITIONS, render_fault_table
from mission.phases import render_markdown, update_doc

DOC = Path(__file__).resolve().parents[2] / "docs" / "mission.md"


def test_the_documented_tables_are_up_to_date_with_the_code():
    text = DOC.read_text()
    assert update_doc(text) == text, "regenerate with: python -m mission.phases docs/mission.md"
    assert render_markdown() in text and render_fault_table() in text


def test_every_failsafe_condition_is_documented():
    text = DOC.read_text()
    for name in CONDITIONS:
        assert f"| `{name}` |" in text
