"""Start-up of a mission: the policy, the rig, telemetry and the log (a new run folder, or ``--resume`` of an
interrupted one), then the runner's loop; ``fieldste mission`` calls :func:`run_mission`."""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Dict, Optional

from drivers.interfaces import Clock
from mission.config import MissionConfig
from mission.log import MissionLog
from mission.rig import build_rig
from mission.runner import MissionResult, MissionRunner, make_mission_policy


def open_telemetry(cfg: MissionConfig, clock: Clock):
    """The mission's :class:`mission.telemetry.Telemetry`, or None when disabled."""
    tc = cfg.telemetry
    if not tc.enabled:
        return None
    from mission.telemetry import Telemetry
    return Telemetry(tc.session, cfg.robot_id, commands_enabled=tc.remote_commands, command_key=tc.command_key,
                     clock=clock, acl_file=tc.acl_file)


def science_from_header(cfg: MissionConfig, header: Dict[str, Any]) -> MissionConfig:
    """``cfg`` with what decides the estimate taken from a log header (env, seed, policy, plume, conversion,
    sampling, step limit), so a resumed mission continues the same search; drivers, telemetry and log may
    differ (a renamed port after a reboot)."""
    from mission.config import mission_config_from_dict
    logged = mission_config_from_dict(header["config"])
    return dataclasses.replace(cfg, env=logged.env, seed=logged.seed, policy=logged.policy, plume=logged.plume,
                               conversion=logged.conversion, sampling=logged.sampling,
                               max_steps=logged.max_steps)


def run_mission(cfg: MissionConfig, out_dir: Optional[str] = None, resume_log: Optional[str] = None,
                progress: Optional[Callable[[str, Dict[str, Any]], None]] = None,
                crash_after_steps: Optional[int] = None) -> MissionResult:
    """``fieldste mission``: a new mission in a fresh run folder, or ``resume_log`` continued in place."""
    import json
    from pathlib import Path

    from fieldste.config import EnvConfig, from_dict
    from mission.log import LOG_NAME, read_log
    if resume_log is not None:
        contents = read_log(resume_log)
        if contents.finished:
            raise ValueError(f"{resume_log}: the mission already finished (it has a result record)")
        cfg = science_from_header(cfg, contents.header)
        env = from_dict(EnvConfig, contents.header["env"])
        rp = MissionRunner.resume_point(contents)
        policy, info = make_mission_policy(cfg, env)      # a bad model fails here, before any driver opens
        rig = build_rig(cfg, env, start_pose=rp.last_pose if cfg.drivers.kind != "real" else None,
                        start_s=float(contents.records[-1]["t_s"]))
        log_path = Path(resume_log)
    else:
        env = cfg.env_config()
        rp = None
        policy, info = make_mission_policy(cfg, env)
        rig = build_rig(cfg, env)
        folder = Path(out_dir) if out_dir else Path(cfg.log.dir) / f"{cfg.robot_id}-{time.strftime('%Y%m%d-%H%M%S')}"
        log_path = folder / LOG_NAME
    tel = None
    try:
        tel = open_telemetry(cfg, rig.clock)
        with MissionLog(log_path, fsync=cfg.log.fsync, append=resume_log is not None) as log:
            runner = MissionRunner(cfg, rig, log, env=env, policy=policy, policy_info=info, telemetry=tel,
                                   progress=progress, resume=rp, crash_after_steps=crash_after_steps)
            result = runner.run()
    finally:
        rig.close()
        if tel is not None:
            tel.close()
    (log_path.parent / "summary.json").write_text(json.dumps(result.summary(), indent=1) + "\n")
    return result
