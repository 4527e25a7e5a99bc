"""``fieldste demo``: a headless simulated mission on the embedded default config (the lab set-up, simulated
drivers, simulated clock), with a progress line per step. It ends with the estimate, the error to the true
source and the distance travelled, and leaves a run folder: ``mission.jsonl`` (the mission log),
``summary.json`` (``success``, ``estimate_xyq``, ``error_m``, ``steps``, ``travel_m``, ``decision_ms_median``) and
``mission.png`` (the trajectory over the plume and the final belief).

``--hil`` runs the same mission through the real drivers against the device emulators: the Limo and the SCD30
on ptys, the FAST-LIO2 pose over Zenoh on 127.0.0.1 (multicast scouting off). That runs in real time, so the
hil demo is shortened (:data:`HIL_OVERRIDES`): settle and recovery cut to seconds, an SCD30 tau63 of 0.5 s (at
its 2 s interval), faster motion, at most ``HIL_MAX_STEPS`` moves, and (without ``--seed``/``--config``) seed
:data:`HIL_DEFAULT_SEED`, a scenario infotaxis solves in about 12 steps; it says so in its output. The hil run is
real-time and its noise draws depend on timing, so its trajectory is not reproducible step for step.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Dict, Optional, TextIO, Tuple

from fieldste.config import to_dict
from mission.config import MissionConfig, default_mission_config, load_mission_config, mission_config_from_dict
from mission.log import LOG_NAME, MissionLog, read_log
from mission.plot import save_mission_png
from mission.replay import mission_figure
from mission.runner import MissionResult, MissionRunner, build_rig, make_mission_policy

SUMMARY_KEYS = ("success", "estimate_xyq", "error_m", "steps", "travel_m", "decision_ms_median")
HIL_MAX_STEPS = 25
HIL_DEFAULT_SEED = 27   # without --seed (and --config), --hil takes a scenario solved in ~12 steps (about a minute)
HIL_OVERRIDES: Dict[str, Any] = {
    "max_steps": HIL_MAX_STEPS,
    "sampling": {"settle_s": 8.0, "recovery_s": 0.5, "read_timeout_s": 5.0},
    "drivers": {"kind": "hil", "hil": {"scd30_tau63_s": 0.5, "scd30_interval_s": 2, "limo_rate_hz": 50.0,
                                       "pose_rate_hz": 20.0}},
    "motion": {"max_linear_mps": 0.5, "max_angular_radps": 2.5, "heading_gain_per_s": 4.0,
               "distance_gain_per_s": 3.0, "control_hz": 20.0, "timeout_s": 20.0},
}


def _merge(base: Dict[str, Any], over: Dict[str, Any]) -> Dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def override(cfg: MissionConfig, changes: Dict[str, Any]) -> MissionConfig:
    """``cfg`` with nested ``changes`` applied (validated like a file)."""
    return mission_config_from_dict(_merge(to_dict(cfg), changes))


def hil_config(cfg: MissionConfig, max_steps: Optional[int] = None) -> MissionConfig:
    """The shortened real-time configuration of the hil demo."""
    ch = dict(HIL_OVERRIDES)
    if cfg.max_steps is not None:
        ch["max_steps"] = min(cfg.max_steps, HIL_MAX_STEPS)
    if max_steps is not None:
        ch["max_steps"] = max_steps
    return override(cfg, ch)


class ProgressPrinter:
    """One line per step (and per notable phase change) to ``stream``."""

    def __init__(self, stream: Optional[TextIO] = None, mg_m3_per_ppm: Optional[float] = None):
        self.stream = stream
        self.mg_m3_per_ppm = mg_m3_per_ppm   # shows the SCD30's ppm (above background) beside mg/m^3

    def __call__(self, kind: str, d: Dict[str, Any]) -> None:
        if kind == "decision":
            ex, ey, q = d["estimate_xyq"]
            note = "  (kept inside the area)" if d["corrected"] else ""
            ppm = d.get("excess_ppm")
            if ppm is None and self.mg_m3_per_ppm:
                ppm = d["z_mg_m3"] / self.mg_m3_per_ppm
            ppm_text = "" if ppm is None else f" ({ppm:6.1f} ppm above background)"
            self._p(f"step {d['step']:3d}/{d['max_steps']}  t {d['t_s']:7.1f} s  at ({d['x_m']:5.2f}, "
                    f"{d['y_m']:5.2f})  z {d['z_mg_m3']:7.1f} mg/m^3{ppm_text}  estimate ({ex:5.2f}, {ey:5.2f}) "
                    f"q {q:6.1f} mg/s  std {d['std_xy_m']:5.2f} m  heading {math.degrees(d['heading_rad']):6.1f} "
                    f"deg  decision {d['decision_ms']:6.1f} ms{note}")
        elif kind == "phase" and (d["phase"] in ("SETTLE", "HOLD", "TERMINATE") or d["event"] in
                                  ("settled", "hold_cleared", "resume", "start")):
            extra = f"  ({d['detail']})" if d.get("detail") else ""
            self._p(f"t {d['t_s']:7.1f} s  phase {d['phase']} [{d['event']}]{extra}")

    def _p(self, text: str) -> None:
        stream = self.stream if self.stream is not None else sys.stdout
        stream.write(text + "\n")
        stream.flush()


def write_outputs(out_dir: Path, result: MissionResult, runner: MissionRunner) -> Tuple[Path, Path]:
    """summary.json and mission.png in ``out_dir``."""
    summary = result.summary()
    assert tuple(summary) == SUMMARY_KEYS
    sp = out_dir / "summary.json"
    sp.write_text(json.dumps(summary, indent=1) + "\n")
    return sp, save_mission_png(mission_figure(read_log(runner.log.path), runner.pf), out_dir / "mission.png")


def default_out_dir(cfg: MissionConfig, hil: bool) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(cfg.log.dir) / f"demo-{'hil-' if hil else ''}seed{cfg.seed}-{stamp}"


def run_demo(hil: bool = False, seed: Optional[int] = None, out: Optional[str] = None,
             config: Optional[str] = None, max_steps: Optional[int] = None, stream: Optional[TextIO] = None,
             cfg: Optional[MissionConfig] = None) -> Tuple[MissionResult, Path]:
    """Run the demo mission; returns the result and the run folder."""
    if cfg is None:
        cfg = load_mission_config(config) if config else default_mission_config()
        if hil and seed is None and not config:
            seed = HIL_DEFAULT_SEED
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=int(seed))
    if hil:
        cfg = hil_config(cfg, max_steps)
    elif max_steps is not None:
        cfg = dataclasses.replace(cfg, max_steps=int(max_steps))
    env = cfg.env_config()
    out_dir = Path(out) if out else default_out_dir(cfg, hil)
    pr = ProgressPrinter(stream, mg_m3_per_ppm=cfg.conversion.factor())
    kind = cfg.drivers.kind
    if hil:
        pr._p(f"fieldste demo --hil: real drivers against the emulators (Limo and SCD30 on ptys, pose over Zenoh "
              f"on 127.0.0.1, multicast off), in REAL time; shortened: settle {cfg.sampling.settle_s:g} s, "
              f"recovery {cfg.sampling.recovery_s:g} s, SCD30 tau63 {cfg.drivers.hil.scd30_tau63_s:g} s at its "
              f"{cfg.drivers.hil.scd30_interval_s} s interval, faster moves, at most {env.max_steps} steps; "
              f"seed {cfg.seed}.")
    else:
        pr._p(f"fieldste demo: {env.name} set-up ({env.area_m[0]:g} m x {env.area_m[1]:g} m, {env.step_m:g} m "
              f"steps), {kind} drivers, simulated clock, policy {cfg.policy.name}, seed {cfg.seed}; settle "
              f"{cfg.sampling.settle_s:g} s, recovery {cfg.sampling.recovery_s:g} s (simulated time).")
    policy, info = make_mission_policy(cfg, env)       # a bad ONNX model fails here, before any driver opens
    rig = build_rig(cfg, env)
    if rig.scenario is not None:
        sc = rig.scenario
        pr._p(f"true source ({sc.source_xy_m[0]:.2f}, {sc.source_xy_m[1]:.2f}) q {sc.q_mg_s:.1f} mg/s; start "
              f"({sc.start_xy_m[0]:.2f}, {sc.start_xy_m[1]:.2f}); wind {sc.V_m_s:.2f} m/s, chi {sc.chi_deg:.0f} deg: "
              f"the plume extends toward (sin chi, -cos chi) = ({math.sin(sc.chi_rad):.2f}, "
              f"{-math.cos(sc.chi_rad):.2f})")
    with MissionLog(out_dir / LOG_NAME, fsync=cfg.log.fsync) as log:
        runner = MissionRunner(cfg, rig, log, env=env, policy=policy, policy_info=info, progress=pr)
        t0 = time.monotonic()
        result = runner.run()
        wall = time.monotonic() - t0
    sp, pp = write_outputs(out_dir, result, runner)
    ex, ey, q = result.estimate_xyq
    err = "-" if result.error_m is None else f"{result.error_m:.2f} m"
    med = "-" if result.decision_ms_median is None else f"{result.decision_ms_median:.1f} ms"
    pr._p(f"end: {result.reason}{' (' + result.detail + ')' if result.detail else ''} after {result.steps} steps; "
          f"estimate ({ex:.2f}, {ey:.2f}) q {q:.1f} mg/s, std {result.std_xy_m:.3f} m; error to the true source "
          f"{err}; travelled {result.travel_m:.2f} m; decision median {med}; success {result.success}; "
          f"{wall:.1f} s wall")
    pr._p(f"run folder: {out_dir}  ({LOG_NAME}, {sp.name}, {pp.name})")
    return result, out_dir


def add_arguments(p) -> None:
    p.add_argument("--hil", action="store_true",
                   help="real drivers against the emulators (ptys, Zenoh on loopback), shortened, real time")
    p.add_argument("--seed", type=int, default=None, help="scenario and filter seed (default: the config's)")
    p.add_argument("--out", default=None, help="run folder (default: runs/demo-...)")
    p.add_argument("--config", default=None, help="mission config YAML (default: the embedded one)")
    p.add_argument("--max-steps", type=int, default=None, help="override the step limit")


def run_cli(args) -> int:
    result, _ = run_demo(hil=args.hil, seed=args.seed, out=args.out, config=args.config,
                         max_steps=args.max_steps)
    return 0


__all__ = ["run_demo", "hil_config", "override", "SUMMARY_KEYS", "write_outputs"]
