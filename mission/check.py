"""``fieldste mission --check``: validate the config and probe each driver (open, one sample, close); the base is
never armed or moved."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List

from drivers.errors import DriverError
from mission.config import MissionConfig
from mission.rig import build_rig
from mission.runner import make_mission_policy


@dataclass(frozen=True)
class ProbeResult:
    driver: str
    ok: bool
    detail: str


def check_drivers(cfg: MissionConfig) -> List[ProbeResult]:
    """``fieldste mission --check``: open each driver, read one sample, close; the base is never armed or moved.
    The policy is loaded too (an ONNX model is checked)."""
    env = cfg.env_config()
    out: List[ProbeResult] = []
    try:
        pol, info = make_mission_policy(cfg, env)
        out.append(ProbeResult("policy", True, f"{info['name']}" + (f" sha256 {info['model_sha256'][:12]}"
                                                                     if info.get("model_sha256") else "")))
    except ValueError as exc:
        out.append(ProbeResult("policy", False, str(exc)))
    rig = build_rig(cfg, env)
    try:
        for name, drv, probe in (("pose", rig.pose, _probe_pose), ("gas", rig.gas, _probe_gas),
                                 ("base", rig.base, _probe_base)):
            try:
                drv.open()
                detail = probe(drv, cfg)
                out.append(ProbeResult(name, True, f"{rig.identities.get(name, '')}: {detail}"))
            except (DriverError, OSError) as exc:
                out.append(ProbeResult(name, False, f"{rig.identities.get(name, '')}: {type(exc).__name__}: {exc}"))
            finally:
                try:
                    drv.close()
                except Exception:
                    pass
    finally:
        rig.close()
    return out


def _probe_pose(pose, cfg: MissionConfig) -> str:
    p = pose.latest()
    return f"pose ({p.x_m:.2f}, {p.y_m:.2f}, yaw {math.degrees(p.yaw_rad):.0f} deg), age {pose.age_s():.2f} s"


def _probe_gas(gas, cfg: MissionConfig) -> str:
    s = gas.read(cfg.sampling.read_timeout_s)
    return f"CO2 {s.co2_ppm:.1f} ppm, {s.temperature_c:.1f} C, {s.humidity_rh:.0f} %RH"


def _probe_base(base, cfg: MissionConfig) -> str:
    st = base.status()
    return (f"battery {st.battery_v:.2f} V, estop {st.estop}, faults {list(st.faults) or 'none'}, "
            f"armed {st.armed}")

