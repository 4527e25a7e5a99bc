"""Where a figure came from: the commit of the tree that produced it (torch-free, for benchmarks and training)."""
from __future__ import annotations

import subprocess
from pathlib import Path


def git_commit(where: Path | str, short: bool = False) -> str:
    """The commit checked out at ``where`` (``git rev-parse HEAD``, or its short form), or ``"unknown"`` outside a
    git work tree or without git."""
    cmd = ["git", "rev-parse", *(["--short"] if short else []), "HEAD"]
    try:
        out = subprocess.run(cmd, cwd=str(where), capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else "unknown"
