"""Every policy shipped in models/ has its model card, is listed in models/README.md, passes OnnxPolicy's checks
for the environment it was trained on (its ONNX metadata) and runs an episode through `fieldste evaluate`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fieldste.config import load_env_config
from mission.cli import main

ort = pytest.importorskip("onnxruntime")

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
MODELS = sorted(MODELS_DIR.glob("*.onnx"))


def test_models_are_shipped():
    assert {"cig-sac-env1", "cig-sac-lab"} <= {m.stem for m in MODELS}


@pytest.mark.parametrize("model", MODELS, ids=lambda p: p.stem)
def test_every_shipped_model_has_a_card_and_runs_in_its_environment(model, tmp_path, capsys):
    from fieldste.onnx_policy import OnnxPolicy
    card = model.with_suffix(".md")
    assert card.is_file(), f"{model.name} has no model card {card.name}"
    assert model.name in (MODELS_DIR / "README.md").read_text()
    assert (MODELS_DIR / f"{model.stem}-learning-curve.png").is_file()
    meta = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    env = meta["fieldste.env"]
    assert model.stem.endswith(env) and meta["fieldste.variant"] == "cig-sac"
    assert f"{int(meta['fieldste.episodes']):,}" in card.read_text()     # the card names the shipped checkpoint
    OnnxPolicy(model, load_env_config(env))                              # the start-up checks pass
    out = tmp_path / "e.json"
    assert main(["evaluate", "--env", env, "--policy", f"onnx:{model}", "--episodes", "1", "--seed", "0",
                 "--no-progress", "--json", str(out)]) == 0
    capsys.readouterr()
    (ep,) = json.loads(out.read_text())["episodes_detail"]
    assert ep["steps"] >= 1
