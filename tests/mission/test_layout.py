"""mission/ keeps one job per file: only the rig builds on the simulator."""

from __future__ import annotations

import ast
from pathlib import Path

import mission

MISSION_DIR = Path(mission.__file__).resolve().parent


def _imported_roots(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


def test_rig_is_the_only_mission_module_that_imports_sim():
    importers = sorted(p.name for p in MISSION_DIR.glob("*.py") if "sim" in set(_imported_roots(p)))
    assert importers == ["rig.py"]
