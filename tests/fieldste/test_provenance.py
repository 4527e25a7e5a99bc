"""The commit a figure records (fieldste/provenance.py): what ``git rev-parse`` says, or ``unknown``."""
import shutil
import subprocess

import pytest

from fieldste.provenance import git_commit


def _repo(tmp_path):
    def git(*args):
        return subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True, text=True).stdout
    git("init", "-q")
    (tmp_path / "f.txt").write_text("x\n")
    git("add", "f.txt")
    git("-c", "user.name=t", "-c", "user.email=t@example.invalid", "commit", "-qm", "one")
    return git("rev-parse", "HEAD").strip()


def test_the_commit_is_the_checked_out_one_in_full_or_short(tmp_path):
    if shutil.which("git") is None:
        pytest.skip("no git on this machine")
    head = _repo(tmp_path)
    assert git_commit(tmp_path) == head and len(head) == 40
    short = git_commit(tmp_path, short=True)
    assert head.startswith(short) and 4 <= len(short) < 40


def test_outside_a_work_tree_or_a_missing_folder_it_is_unknown(tmp_path):
    assert git_commit(tmp_path) == "unknown"           # tmp_path is no git work tree
    assert git_commit(tmp_path / "absent") == "unknown"  # cwd that does not exist: OSError, not a crash
