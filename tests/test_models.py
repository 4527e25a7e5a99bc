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


@pytest.mark.parametrize("model", MODELS, ids=lambda p: p.stem)
def test_every_shipped_model_is_refused_in_every_other_env_naming_both(model):
    from fieldste.config import ENV_NAMES
    from fieldste.onnx_policy import ENV_KEY, OnnxPolicy, PolicyModelError
    meta = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map
    own = meta[ENV_KEY]
    assert own in ENV_NAMES
    OnnxPolicy(model, load_env_config(own))
    for env in ENV_NAMES:
        if env == own:
            continue
        with pytest.raises(PolicyModelError, match=rf"{model.name}: trained for env {own} \(.*\), asked to run in "
                                                   rf"env {env} \(.*--allow-other-env"):
            OnnxPolicy(model, load_env_config(env))


def test_the_demo_default_is_the_lab_model_on_the_lab_config():
    from fieldste.onnx_policy import OnnxPolicy
    from mission.config import default_mission_config
    cfg = default_mission_config()
    assert cfg.env == "lab" and Path(cfg.policy.model_path).name == "cig-sac-lab.onnx"
    pol = OnnxPolicy(cfg.policy.model_path, cfg.env_config())
    assert pol.model_env == "lab" and pol.other_env is None
