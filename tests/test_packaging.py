"""The wheel ships every package and its data, and the layers import only downward (DESIGN.md)."""

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {"fieldste": set(), "drivers": {"fieldste"}, "sim": {"fieldste", "drivers"},
          "mission": {"fieldste", "drivers", "sim"}}


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_layers_import_only_downward(layer):
    forbidden = set(LAYERS) - LAYERS[layer] - {layer}
    bad = [(str(p.relative_to(ROOT)), m) for p in (ROOT / layer).rglob("*.py") for m in _imports(p) if m in forbidden]
    assert not bad, f"{layer} must not import {sorted(forbidden)}: {bad}"


def test_science_core_imports_torch_only_in_the_learning_subpackage():
    def imports_torch(p):
        body = ast.parse(p.read_text()).body
        return "torch" in ({n.names[0].name.split(".")[0] for n in body if isinstance(n, ast.Import)}
                           | {n.module.split(".")[0] for n in body if isinstance(n, ast.ImportFrom) and n.module})
    files = [p for layer in LAYERS for p in (ROOT / layer).rglob("*.py") if imports_torch(p)]
    bad = [str(p) for p in files if (ROOT / "fieldste" / "learn") not in p.parents]
    assert not bad, f"torch imported at module level outside fieldste/learn (the robot has no torch): {bad}"
    assert files, "fieldste/learn imports torch (the test would not see a stray import otherwise)"


def test_installed_wheel_imports_every_package(tmp_path):
    wheel_dir = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(wheel_dir), str(ROOT)], check=True, capture_output=True)
    wheel = next(wheel_dir.glob("fieldste-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for pkg in LAYERS:
        assert f"{pkg}/__init__.py" in names, f"{pkg} missing from the wheel"
    assert "fieldste/configs/env1.yaml" in names and "fieldste/configs/lab.yaml" in names
    assert not any(n.startswith("tests/") for n in names)
    assert "models/cig-sac-lab.onnx" in names      # the embedded config's policy, beside mission/
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    code = ("import sys, fieldste, drivers, sim, mission\n"
            "from fieldste.config import load_env_config\n"
            "load_env_config('env1'); load_env_config('lab')\n"
            "from mission.config import default_mission_config\n"
            "p = default_mission_config().policy.model_path\n"
            f"assert p.startswith({str(target)!r}) and __import__('os').path.isfile(p), p\n"
            "for m in (fieldste, drivers, sim, mission):\n"
            f"    assert m.__file__.startswith({str(target)!r}), m.__file__\n")
    subprocess.run([sys.executable, "-I", "-c", f"import sys; sys.path.insert(0, {str(target)!r})\n" + code],
                   check=True, cwd=tmp_path, capture_output=True)
