"""The same mission through the REAL drivers against the device emulators: the Limo and the SCD30 on ptys, the
FAST-LIO2 pose over Zenoh on 127.0.0.1 (multicast scouting off). Real time, so these runs are short: the SCD30
measures every 2 s / speedup 4 with a tau63 of 0.1 s, settle and recovery are cut to fractions of a second."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable, Dict, Optional

import pytest

from mission.config import MissionConfig, default_mission_config
from mission.demo import hil_config, override
from mission.log import LOG_NAME, MissionLog, read_log
from mission.replay import replay
from mission.rig import build_rig
from mission.runner import MissionRunner

FAST = {"drivers": {"hil": {"scd30_speedup": 4.0, "scd30_tau63_s": 0.1}},
        "sampling": {"settle_s": 2.0, "recovery_s": 0.3, "read_timeout_s": 3.0}}


def hil_cfg(seed: int, max_steps: int) -> MissionConfig:
    return override(hil_config(override(default_mission_config(), {"seed": seed}), max_steps=max_steps), FAST)


def run_hil(tmp_path: Path, cfg: MissionConfig, at_step: Optional[Dict[int, Callable]] = None):
    env = cfg.env_config()
    rig = build_rig(cfg, env)
    box: Dict[str, Any] = {}

    def progress(kind, d):
        if kind == "decision" and at_step and d["step"] in at_step:
            at_step[d["step"]](rig, box["runner"])

    path = tmp_path / LOG_NAME
    try:
        with MissionLog(path) as log:
            runner = MissionRunner(cfg, rig, log, env=env, progress=progress)
            box["runner"] = runner
            result = runner.run()
    finally:
        rig.close()
    return result, runner, rig, read_log(path)


@pytest.mark.timeout(120)
def test_hil_mission_runs_through_the_real_drivers_and_logs_every_reading(tmp_path):
    cfg = hil_cfg(seed=27, max_steps=4)
    result, runner, rig, log = run_hil(tmp_path, cfg)
    h = log.header
    assert h["driver_kind"] == "hil"
    assert "LimoBase" in h["drivers"]["base"] and "SCD30Sensor" in h["drivers"]["gas"]
    assert "ZenohPoseSource" in h["drivers"]["pose"] and "tcp/127.0.0.1:" in h["drivers"]["pose"]
    assert result.reason in ("step_limit", "converged")
    assert result.n_measurements == result.steps + 1 == len(log.of("measurement"))
    assert len(log.of("sample")) == runner.samples_read and runner.samples_read > result.n_measurements
    limo = rig.emulators[0]
    assert len(limo.received(0x111)) > 10                              # velocity commands went over the pty
    x, y, _ = rig.world.robot.get()
    last = log.of("measurement")[-1]
    assert math.hypot(x - last["x_m"], y - last["y_m"]) < 0.1            # the pose came back over Zenoh
    assert all(mv["reason"] == "arrived" for mv in log.of("move"))
    for mv, m in zip(log.of("move"), log.of("measurement")[1:]):       # the recovery wait, in real time
        assert min(m["sample_stamp_s"]) - mv["t_s"] >= 0.3 - 1e-6
    assert replay(str(log.path)).match


@pytest.mark.timeout(120)
def test_hil_base_estop_ends_the_mission(tmp_path):
    def estop(rig, runner):
        rig.emulators[0].faults.estop = True

    result, _, _, log = run_hil(tmp_path, hil_cfg(seed=27, max_steps=6), at_step={2: estop})
    assert result.reason == "estop"
    assert log.of("move")[-1]["reason"] in ("estop", "fault", "driver_error")
    assert result.steps == 2


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_hil_mission_finds_the_source_within_one_metre(tmp_path):
    result, _, _, log = run_hil(tmp_path, hil_cfg(seed=50, max_steps=60))
    assert result.reason == "converged"
    assert result.error_m < 1.0
    assert replay(str(log.path)).match


@pytest.mark.timeout(120)
def test_hil_mission_survives_an_scd30_whose_first_reading_after_start_is_zero(tmp_path):
    """The SCD30 firmware's 0 ppm first reading after a (re)start must not become the background (it would make
    every later reading look like a 420 ppm plume): the driver drops it, and the background is a median."""
    from sim.scd30_emulator import SCD30Emulator
    cfg = hil_cfg(seed=27, max_steps=2)
    env = cfg.env_config()
    rig = build_rig(cfg, env)
    scd = next(e for e in rig.emulators if isinstance(e, SCD30Emulator))
    scd.faults.zero_after_start = True
    path = tmp_path / LOG_NAME
    try:
        with MissionLog(path) as log:
            result = MissionRunner(cfg, rig, log, env=env).run()
        assert rig.gas.samples_discarded >= 1
    finally:
        rig.close()
    log = read_log(path)
    assert result.reason in ("step_limit", "converged")
    bg = log.of("background")[0]["background_ppm"]
    assert bg == pytest.approx(cfg.drivers.sim.background_ppm, abs=60.0)
    assert all(v > 0.0 for s in log.of("sample") for v in [s["co2_ppm"]])
