"""The robot's runtime dependency set: small, and installable from wheels on the Jetson (CPython 3.8, aarch64).

JetPack 5 is Ubuntu 20.04 (glibc 2.31), so a wheel tagged manylinux_2_17 (= manylinux2014) up to manylinux_2_31
installs there. pip's ``--platform manylinux2014_aarch64`` alone would refuse eclipse-zenoh 1.5.1, whose only
aarch64 wheel is manylinux_2_28, although the Jetson runs it: the dry run below lists every tag the Jetson takes.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.tags import Tag
from packaging.utils import parse_wheel_filename

ROOT = Path(__file__).resolve().parents[1]
JETSON_ENV = {"python_version": "3.8", "python_full_version": "3.8.10", "platform_machine": "aarch64",
              "sys_platform": "linux", "platform_system": "Linux", "os_name": "posix",
              "implementation_name": "cpython", "platform_python_implementation": "CPython", "extra": ""}
JETSON_PLATFORMS = [f"manylinux_2_{v}_aarch64" for v in range(31, 16, -1)] + ["manylinux2014_aarch64"]
RUNTIME = {"numpy", "scipy", "onnxruntime", "pyserial", "eclipse-zenoh", "pyyaml",
           "sensirion-i2c-scd30", "sensirion-i2c-driver"}      # the SCD30 on I2C (drivers.scd30.bus: i2c)


def runtime_requirements(env: dict) -> list:
    """The installed fieldste's requirements without an extra whose marker holds in ``env``."""
    out = []
    for text in metadata.requires("fieldste") or []:
        req = Requirement(text)
        if req.marker is None or req.marker.evaluate(dict(env)):
            out.append(req)
    return out


def test_runtime_set_is_the_robots_small_set_without_scikit_learn_or_matplotlib():
    names = {r.name.lower() for r in runtime_requirements(JETSON_ENV)}
    assert names == RUNTIME
    here = {r.name.lower() for r in runtime_requirements({**JETSON_ENV, "python_version": "3.11"})}
    assert here == RUNTIME
    for extra, pkg in (("plot", "matplotlib"), ("dev", "scikit-learn"), ("train", "scikit-learn")):
        assert any(Requirement(t).name == pkg and Requirement(t).marker.evaluate({"extra": extra})
                   for t in metadata.requires("fieldste") if "extra ==" in t)


def test_python_38_gets_the_pins_of_deploy_install_sh():
    pins = {r.name: str(r.specifier) for r in runtime_requirements(JETSON_ENV)}
    assert pins["onnxruntime"] == "==1.16.3" and pins["eclipse-zenoh"] == "==1.5.1"
    install_sh = (ROOT / "deploy" / "install.sh").read_text()
    assert "onnxruntime==1.16.3; python_version < \"3.9\"" in install_sh
    assert "eclipse-zenoh==1.5.1; python_version < \"3.9\"" in install_sh
    newer = {r.name: str(r.specifier) for r in runtime_requirements({**JETSON_ENV, "python_version": "3.11"})}
    assert "==" not in newer["onnxruntime"] and "==" not in newer["eclipse-zenoh"]


def test_wheel_metadata_has_no_deprecated_license_table(tmp_path):
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-v", "-w",
                          str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "project.license` as a TOML table is deprecated" not in res.stdout + res.stderr
    wheel = next(tmp_path.glob("fieldste-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert any(n.endswith("licenses/LICENSE") for n in names)
    assert "fieldste/benchmarks/park2022/scenarios.jsonl" in names
    assert "fieldste/benchmarks/park2022/README.md" in names


def _pypi_reachable() -> bool:
    try:
        socket.create_connection(("pypi.org", 443), timeout=5).close()
        return True
    except OSError:
        return False


@pytest.mark.timeout(600)
def test_runtime_set_resolves_to_wheels_for_cpython_38_on_aarch64(tmp_path):
    if not _pypi_reachable():
        pytest.skip("PyPI (pypi.org:443) is unreachable: cannot resolve the Jetson's wheels here")
    reqs = [str(Requirement(f"{r.name}{r.specifier}")) for r in runtime_requirements(JETSON_ENV)]
    report = tmp_path / "report.json"
    cmd = [sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed", "--quiet", "--report",
           str(report), "--python-version", "3.8", "--implementation", "cp", "--only-binary=:all:",
           "--target", str(tmp_path / "t")]
    for plat in JETSON_PLATFORMS:
        cmd += ["--platform", plat]
    res = subprocess.run(cmd + reqs, capture_output=True, text=True)
    assert res.returncode == 0, f"the Jetson's dependency set does not resolve to wheels: {res.stderr[-3000:]}"
    installs = json.loads(report.read_text())["install"]
    jetson_tags = {Tag(i, a, p) for p in JETSON_PLATFORMS + ["any"]
                   for i in ("cp38", "py3", "py38", "py2.py3", "cp3") for a in ("cp38", "abi3", "none")}
    got = {}
    for item in installs:
        fname = item["download_info"]["url"].rsplit("/", 1)[-1]
        assert fname.endswith(".whl"), f"{item['metadata']['name']} resolves to a source release: {fname}"
        name, version, _, tags = parse_wheel_filename(fname)
        tags = {Tag(t.interpreter, t.abi, t.platform) for t in tags}
        expanded = {Tag(i, t.abi, t.platform) for t in tags for i in t.interpreter.split(".")}
        assert expanded & jetson_tags or any(t.abi == "abi3" and t.platform in JETSON_PLATFORMS for t in tags), \
            f"{fname} does not install on CPython 3.8 aarch64"
        got[str(name)] = str(version)
    assert got["onnxruntime"] == "1.16.3" and got["eclipse-zenoh"] == "1.5.1"
    assert RUNTIME <= set(got)
