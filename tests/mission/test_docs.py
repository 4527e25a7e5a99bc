"""docs/mission.md carries the transition table, the failsafe conditions, the fault severities and the exit codes
as generated from the code; the test also fails when the generator itself is broken."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from mission import exits, phases
from mission.failsafe import CONDITIONS, FAULT_SEVERITY, TABLE
from mission.phases import generated_blocks, update_doc

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "mission.md"


def _block(text: str, begin: str, end: str) -> str:
    i, j = text.index(begin), text.index(end)
    return text[i + len(begin) + 1:j]


def test_the_documented_tables_are_up_to_date_with_the_code():
    text = DOC.read_text()
    assert update_doc(text) == text, "regenerate with: python -m mission.phases docs/mission.md"


def test_each_generated_block_holds_one_row_per_item_of_its_table():
    blocks = {b: body for (b, _), body in generated_blocks().items()}
    rows = {b: [ln for ln in body.splitlines() if re.match(r"\| [^-]", ln)][1:] for b, body in blocks.items()}
    assert [r.split("|")[2].strip() for r in rows[phases.BEGIN_MARK]] == [f"`{t.event}`" for t in phases.TABLE]
    assert [r.split("|")[1].strip() for r in rows[phases.CONDITIONS_BEGIN]] == [f"`{c.name}`" for c in TABLE]
    assert len(rows[phases.FAULTS_BEGIN]) == len(FAULT_SEVERITY) + 1
    assert [int(r.split("|")[1]) for r in rows[phases.EXITS_BEGIN]] == [e.code for e in exits.TABLE]
    for (begin, end), body in generated_blocks().items():
        assert _block(DOC.read_text(), begin, end) == body


def test_update_doc_rewrites_a_stale_block():
    text = DOC.read_text()
    stale = text.replace("| `pose_frozen` |", "| `pose_frozen_old` |").replace("| 130 |", "| 131 |")
    assert stale != text
    assert update_doc(stale) == text


def test_the_maintenance_command_rewrites_the_file_it_is_given_or_prints_the_transition_table(tmp_path):
    f = tmp_path / "mission.md"
    f.write_text(DOC.read_text().replace("| `pose_frozen` |", "| `pose_frozen_old` |"))
    subprocess.run([sys.executable, "-m", "mission.phases", str(f)], cwd=ROOT, check=True)
    assert f.read_text() == DOC.read_text()
    out = subprocess.run([sys.executable, "-m", "mission.phases"], cwd=ROOT, check=True, capture_output=True, text=True)
    assert out.stdout == phases.render_markdown()


def test_every_failsafe_condition_is_documented():
    text = DOC.read_text()
    for name in CONDITIONS:
        assert f"| `{name}` |" in text
