"""docs/config.md is generated from the config dataclasses; `fieldste config --defaults` is loadable YAML."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from fieldste.config import EnvConfig
from mission.cli import main
from mission.config import MissionConfig, mission_config_from_dict
from mission.config_reference import defaults_yaml, reference_markdown, sections, type_text, unit_of

DOC = Path(__file__).resolve().parents[2] / "docs" / "config.md"


def test_docs_config_md_is_current_with_the_dataclasses():
    assert DOC.read_text() == reference_markdown(), "regenerate with: fieldste config --markdown > docs/config.md"


def test_every_key_of_both_configs_has_a_row():
    text = reference_markdown()
    for cls in (MissionConfig, EnvConfig):
        for _, _, rows in sections(cls):
            for r in rows:
                assert f"| `{r.key}` |" in text
    assert "| `failsafe.pose_max_age_s` | float | `1.0` | [0.001, 600] | s | older: HOLD |" in text
    assert "| `plume.q_mg_s` | [float, float] | `required` | [0, inf] | mg/s | release rate, mg/s |" in text
    assert "| `drivers.kind` | str | `sim` | one of sim, hil, real |" in text


def test_units_come_from_the_key_suffix():
    assert [unit_of(k) for k in ("D_m2_s", "V_m_s", "q_mg_s", "timeout_s", "step_m", "control_hz",
                                 "max_linear_mps", "temperature_c", "pressure_hpa", "n_particles")] == \
        ["m^2/s", "m/s", "mg/s", "s", "m", "Hz", "m/s", "deg C", "hPa", ""]


def test_type_names_read_as_yaml():
    fields = {f.name: f.type for f in dataclasses.fields(MissionConfig)}
    import typing
    hints = typing.get_type_hints(MissionConfig)
    assert type_text(hints["max_steps"]) == "int or null" and "max_steps" in fields
    assert type_text(typing.get_type_hints(EnvConfig)["area_m"]) == "[float, float]"


def test_config_defaults_prints_commented_yaml_that_loads_back_to_the_defaults(capsys):
    assert main(["config", "--defaults"]) == 0
    text = capsys.readouterr().out
    assert text == defaults_yaml()
    assert "settle_s: 240.0  # float, [0, 86400], s: wait before the search; background is read" in text
    assert text.startswith("# fieldste mission config")
    assert mission_config_from_dict(yaml.safe_load(text)) == MissionConfig()


def test_config_needs_one_of_its_options(capsys):
    import pytest
    with pytest.raises(SystemExit) as exc:
        main(["config"])
    assert exc.value.code == 2


def test_every_key_says_what_it_means():
    missing = [r.key for cls in (MissionConfig, EnvConfig) for _, _, rows in sections(cls) for r in rows
               if not r.meaning]
    assert not missing, f"document these keys (rng_field(doc=...) or a '#: text' line above the field): {missing}"


def test_a_sphinx_style_comment_above_a_field_is_its_meaning():
    text = reference_markdown()
    row = "| `drivers.limo.baudrate` | int | `460800` | [1200, 4000000] | - | serial speed (the Limo uses 460800 8N1) |"
    assert row in text
