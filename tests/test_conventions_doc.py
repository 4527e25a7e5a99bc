"""docs/conventions.md names, for every choice, the test that pins it: each named test must exist."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_test_named_in_the_conventions_exists():
    doc = (ROOT / "docs" / "conventions.md").read_text()
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", doc))
    assert len(named) > 20
    defined = set()
    for f in (ROOT / "tests").rglob("test_*.py"):
        defined |= set(re.findall(r"^def (test_[a-z0-9_]+)", f.read_text(), flags=re.M))
    missing = sorted(named - defined)
    assert not missing, f"docs/conventions.md names tests that do not exist: {missing}"
