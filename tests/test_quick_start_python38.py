"""The quick start on Python 3.8 (the Jetson's): ``.ci/setup`` installs there the test tools that exist for 3.8 and
says which tests skip; on Python >= 3.10 (CI) it installs what it always did."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from packaging.requirements import Requirement

try:
    import tomllib
except ImportError:                     # Python < 3.11: pytest's own TOML reader
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
NEEDS_310 = {"torch", "onnxscript", "ray", "foxglove-sdk", "websockets", "rosbags"}
"""What the dev extra leaves out below Python 3.10: none of them has a release for 3.8 that fits (torch 2.13.0,
the pinned local CPU wheel, needs 3.10; Ray, the Foxglove SDK and rosbags need 3.10)."""


def dev_requirements(python_version: str) -> dict:
    """The dev extra of pyproject.toml on ``python_version``: name -> specifier."""
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]["dev"]
    env = {"python_version": python_version, "python_full_version": f"{python_version}.0", "extra": "dev"}
    reqs = [Requirement(t) for t in extra]
    return {r.name: str(r.specifier) for r in reqs if r.marker is None or r.marker.evaluate(env)}


def test_ci_python_gets_every_test_tool_and_the_torch_pin():
    dev = dev_requirements("3.11")
    assert NEEDS_310 <= set(dev) and dev["torch"] == "==2.13.0"
    assert dev_requirements("3.10") == dev


@pytest.mark.parametrize("python_version", ["3.8", "3.9"])
def test_python_below_310_gets_the_test_tools_less_those_that_need_310(python_version):
    assert set(dev_requirements(python_version)) == set(dev_requirements("3.11")) - NEEDS_310


def test_setup_names_the_left_out_tools_and_the_tests_that_skip():
    text = (ROOT / ".ci" / "setup").read_text()
    assert "sys.version_info < (3, 10)" in text
    assert ("tools leave out torch 2.13.0, onnxscript, Ray and the Foxglove SDK (they need Python >= 3.10): the"
            in text)


def _python38() -> str:
    """A Python 3.8 that runs (a pyenv shim on PATH may not)."""
    for cand in [*sorted(glob.glob(os.path.expanduser("~/.pyenv/versions/3.8.*/bin/python3.8"))),
                 shutil.which("python3.8")]:
        if cand and subprocess.run([cand, "-c", "import sys; sys.exit(sys.version_info[:2] != (3, 8))"],
                                   capture_output=True).returncode == 0:
            return cand
    pytest.skip("no Python 3.8 interpreter here (~/.pyenv/versions/3.8.* or python3.8 on PATH)")


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_quick_start_installs_on_python_38_and_the_learning_tests_skip(tmp_path):
    """A real ``PYTHON=python3.8 bash .ci/setup`` in a copy of the tree (about 2 minutes with a warm pip cache),
    then tests/learn on it: every torch test skips, naming torch, and the config tests pass."""
    py38 = _python38()
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=str(ROOT), capture_output=True,
                           text=True, check=True).stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, tmp_path / f)
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "CI")}
    setup = subprocess.run(["bash", ".ci/setup"], cwd=str(tmp_path), env=dict(env, PYTHON=py38),
                           capture_output=True, text=True, timeout=800)
    assert setup.returncode == 0, setup.stderr[-3000:]
    assert "note: on Python 3.8." in setup.stdout and "the learning, cluster and Foxglove tests skip" in setup.stdout
    venv_py = str(tmp_path / ".venv" / "bin" / "python")
    probe = subprocess.run([venv_py, "-c", "import importlib.util as u; print([m for m in ('pytest', 'numba', "
                            "'gymnasium', 'sklearn', 'matplotlib', 'torch', 'ray') if u.find_spec(m)])"],
                           capture_output=True, text=True, check=True)
    assert probe.stdout.strip() == "['pytest', 'numba', 'gymnasium', 'sklearn', 'matplotlib']"
    run = subprocess.run([venv_py, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "tests/learn"],
                         cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stdout[-3000:]
    skips = [ln for ln in run.stdout.splitlines() if ln.startswith("SKIPPED")]
    assert skips and all("torch" in ln for ln in skips), skips
