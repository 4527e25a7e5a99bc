"""docs/conventions.md and docs/drivers.md name, for every choice, the test that pins it: each named test must
exist."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("doc_name", ["conventions.md", "drivers.md"])
def test_every_test_named_in_the_conventions_exists(doc_name):
    doc = (ROOT / "docs" / doc_name).read_text()
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", doc))
    assert len(named) > 20
    defined = set()
    for f in (ROOT / "tests").rglob("test_*.py"):
        defined |= set(re.findall(r"^def (test_[a-z0-9_]+)", f.read_text(), flags=re.M))
    missing = sorted(named - defined)
    assert not missing, f"docs/{doc_name} names tests that do not exist: {missing}"
