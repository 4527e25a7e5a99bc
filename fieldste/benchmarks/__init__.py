"""Fixed external benchmark scenario sets shipped with the package (``--scenarios NAME``).

Each set is a folder ``<name>/`` holding ``scenarios.jsonl`` (this project's scenario format, fieldste/scenarios.py)
and a ``README.md`` saying where it comes from. :func:`scenario_file` maps a name to its file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Tuple

BENCHMARK_DIR = Path(__file__).resolve().parent
BENCHMARKS: Tuple[str, ...] = ("park2022",)


def scenario_file(name: str) -> Path:
    """The shipped scenario file of benchmark ``name`` (one of :data:`BENCHMARKS`)."""
    if name not in BENCHMARKS:
        raise KeyError(f"unknown benchmark {name!r}; shipped: {list(BENCHMARKS)}")
    return BENCHMARK_DIR / name / "scenarios.jsonl"


__all__ = ["BENCHMARKS", "scenario_file"]
