"""Reproducible scenarios in JSON Lines; malformed lines are named by number."""

import json

import pytest

from fieldste.config import load_env_config
from fieldste.scenarios import KEYS, ScenarioError, generate_scenarios, read_scenarios, write_scenarios
from mission.cli import main

CFG = load_env_config("env1")


def test_cli_writes_one_scenario_per_line_with_the_documented_keys(tmp_path, capsys):
    out = tmp_path / "s.jsonl"
    assert main(["scenarios", "--env", "env1", "--n", "5", "--seed", "3", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 5
    for line in lines:
        d = json.loads(line)
        assert tuple(d) == KEYS
        assert 0 <= d["source_xy_m"][0] <= 60 and 500 <= d["q_mg_s"] <= 3000 and 0 <= d["chi_deg"] <= 360


def test_same_seed_same_scenarios_and_prefix_stable():
    a = generate_scenarios(CFG, 10, 7)
    assert a == generate_scenarios(CFG, 10, 7)
    assert a[:4] == generate_scenarios(CFG, 4, 7)
    assert a != generate_scenarios(CFG, 10, 8)


def test_round_trip(tmp_path):
    scs = generate_scenarios(CFG, 3, 1)
    write_scenarios(tmp_path / "a.jsonl", scs)
    assert read_scenarios(tmp_path / "a.jsonl") == scs


@pytest.mark.parametrize("bad, message", [
    ("{not json", "line 2: not valid JSON"),
    ('{"source_xy_m": [1, 2]}', "line 2: missing key"),
    (None, "line 2: q_mg_s must be a finite number"),
])
def test_malformed_line_names_its_line_number(tmp_path, bad, message):
    good = generate_scenarios(CFG, 1, 0)[0].to_json()
    if bad is None:
        d = json.loads(good)
        d["q_mg_s"] = "lots"
        bad = json.dumps(d)
    p = tmp_path / "bad.jsonl"
    p.write_text(good + "\n" + bad + "\n")
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(")):
        read_scenarios(p)
