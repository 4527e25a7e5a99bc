"""docs/drivers.md names, for every driver choice, the test that pins it: each named test must exist."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_every_test_named_in_the_driver_doc_exists():
    doc = (ROOT / "docs" / "drivers.md").read_text()
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", doc))
    assert len(named) > 20
    defined = set()
    for f in (ROOT / "tests").rglob("test_*.py"):
        defined |= set(re.findall(r"^def (test_[a-z0-9_]+)", f.read_text(), flags=re.M))
    missing = sorted(named - defined)
    assert not missing, f"docs/drivers.md names tests that do not exist: {missing}"
