"""Mission configuration: the embedded default, the deploy examples, the policy forms, strict errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from fieldste.config import ConfigError
from fieldste.units import co2_mg_m3_per_ppm
from mission.config import (
    ConversionConfig,
    default_mission_config,
    load_mission_config,
    mission_config_from_dict,
)

ROOT = Path(__file__).resolve().parents[2]


def test_embedded_default_is_the_lab_setup_on_simulated_drivers():
    cfg = default_mission_config()
    env = cfg.env_config()
    assert (env.name, env.area_m, env.step_m) == ("lab", (8.0, 8.0), 0.5)
    assert cfg.drivers.kind == "sim"
    assert (cfg.sampling.settle_s, cfg.sampling.recovery_s) == (240.0, 5.0)
    assert cfg.policy.name == "infotaxis"


@pytest.mark.parametrize("name, kind", [("lab-limo.yaml", "real"), ("sim.yaml", "sim")])
def test_deploy_examples_load(name, kind):
    cfg = load_mission_config(ROOT / "deploy" / name)
    assert cfg.drivers.kind == kind


def test_policy_may_be_a_name_an_onnx_mapping_or_the_full_form():
    assert mission_config_from_dict({"policy": "entrotaxis"}).policy.name == "entrotaxis"
    p = mission_config_from_dict({"policy": {"onnx": "models/p.onnx"}}).policy
    assert (p.name, p.model_path) == ("onnx", "models/p.onnx")
    p = mission_config_from_dict({"policy": {"name": "infotaxis", "n_headings": 16}}).policy
    assert p.n_headings == 16


def test_errors_name_the_key_path():
    with pytest.raises(ConfigError, match=r"sampling.recovery_s: -1.0 is out of range"):
        mission_config_from_dict({"sampling": {"recovery_s": -1.0}})
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['settle'\]"):
        mission_config_from_dict({"sampling": {"settle": 3}})
    with pytest.raises(ConfigError, match=r"policy.name: 'greedy' is not allowed"):
        mission_config_from_dict({"policy": "greedy"})
    with pytest.raises(ConfigError, match="model_path: the onnx policy needs a model path"):
        mission_config_from_dict({"policy": {"name": "onnx"}})
    with pytest.raises(ConfigError, match="unknown env"):
        mission_config_from_dict({"env": "nowhere"})


def test_real_drivers_need_ports_pose_session_and_plume():
    with pytest.raises(ConfigError, match="drivers.limo.url: required"):
        mission_config_from_dict({"drivers": {"kind": "real"}})
    drv = {"kind": "real", "limo": {"url": "/dev/limo"}, "scd30": {"url": "/dev/scd30"},
           "pose": {"session": {"connect": ["tcp/127.0.0.1:7447"]}}}
    with pytest.raises(ConfigError, match="plume: the real robot needs"):
        mission_config_from_dict({"drivers": drv})
    cfg = mission_config_from_dict({"drivers": drv, "plume": {"tau_s": 50, "D_m2_s": 0.2, "V_m_s": 0.1,
                                                              "chi_deg": 0}})
    assert cfg.drivers.pose.session.connect == ("tcp/127.0.0.1:7447",)


def test_failsafe_thresholds_must_be_ordered():
    with pytest.raises(ConfigError, match="need warn <= hold <= stop"):
        mission_config_from_dict({"failsafe": {"sensor_errors_hold": 20}})


def test_conversion_is_the_ideal_gas_factor_or_a_fixed_one():
    assert ConversionConfig().factor() == pytest.approx(1.7989, abs=1e-4)
    assert ConversionConfig(temperature_c=0.0, pressure_hpa=1000.0).factor() == co2_mg_m3_per_ppm(0.0, 1000.0)
    assert ConversionConfig(use_sensor_temperature=True).factor(35.0) == co2_mg_m3_per_ppm(35.0, 1013.25)
    assert ConversionConfig(mode="fixed", factor_mg_m3_per_ppm=1.8).factor(35.0) == 1.8


def test_max_steps_overrides_the_env_limit():
    assert mission_config_from_dict({"max_steps": 7}).env_config().max_steps == 7


def test_config_file_errors_name_the_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("seed: -3\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: seed: -3 is out of range"):
        load_mission_config(p)


def test_the_gas_sensor_bus_is_modbus_or_i2c_and_the_real_rig_builds_and_names_it():
    from mission.runner import build_rig
    drv = {"kind": "real", "limo": {"url": "/dev/limo"}, "scd30": {"bus": "i2c", "url": "/dev/i2c-1"},
           "pose": {"session": {"connect": ["tcp/127.0.0.1:7447"]}}}
    plume = {"tau_s": 50, "D_m2_s": 0.2, "V_m_s": 0.1, "chi_deg": 0}
    cfg = mission_config_from_dict({"drivers": drv, "plume": plume})
    assert cfg.drivers.scd30.bus == "i2c" and mission_config_from_dict({}).drivers.scd30.bus == "modbus"
    rig = build_rig(cfg, cfg.env_config())          # construction does no I/O
    try:
        from drivers.scd30 import SCD30I2cSensor
        assert isinstance(rig.gas, SCD30I2cSensor) and rig.gas.device == "/dev/i2c-1"
        assert "bus i2c" in rig.identities["gas"] and "/dev/i2c-1" in rig.identities["gas"]
    finally:
        rig.close()
    with pytest.raises(ConfigError, match="drivers.scd30.bus: 'can' is not allowed"):
        mission_config_from_dict({"drivers": {"scd30": {"bus": "can"}}})
    bad = dict(drv, scd30={"bus": "i2c", "url": "socket://10.0.0.2:502"})
    with pytest.raises(ConfigError, match="drivers.scd30.url: .* is a serial URL, but bus is i2c"):
        mission_config_from_dict({"drivers": bad, "plume": plume})


def test_the_base_streams_commands_at_50_hz_by_default():
    assert mission_config_from_dict({}).drivers.limo.stream_hz == 50.0


def test_a_nan_sensor_temperature_falls_back_to_the_configured_one():
    import math
    cfg = ConversionConfig(use_sensor_temperature=True)
    assert cfg.factor(math.nan) == ConversionConfig().factor()
