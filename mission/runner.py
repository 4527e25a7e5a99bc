"""The mission loop: drivers, particle filter, policy, failsafes, mission log and optional telemetry, with every
wait through the injected clock.

Each tick the runner observes the drivers (pose age and position, base status, sensor error count, the Zenoh
session), lets the :class:`~mission.failsafe.FailsafeArbiter` rank the conditions, and calls the pure
:func:`mission.phases.step`; it then carries out the actions that come back (read the background, take the
reading, update the filter, decide and move, stop, disarm, finish). Everything measured goes to the log as it
happens.

A :class:`Rig` is the set of drivers a mission runs on: ``sim`` (simulated drivers on a plume world, simulated
clock), ``hil`` (the real Limo, SCD30 and Zenoh pose drivers against their emulators on ptys and Zenoh on
127.0.0.1, in real time) or ``real``.

Resume (:meth:`MissionRunner.resume_point`): the filter is rebuilt by replaying the logged measurements with the
logged seed, the step count, travel and background are restored, and the mission continues with SENSE where the
robot stands (or restarts SETTLE if it had not finished).
"""

from __future__ import annotations

import dataclasses
import math
import platform
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from drivers.errors import DriverError
from drivers.interfaces import Clock, GasSample, GasSensor, MonotonicClock, PoseSource, RobotBase
from drivers.motion import move_step
from fieldste.config import EnvConfig, to_dict
from fieldste.episode import outcome
from fieldste.filter import ParticleFilter
from fieldste.policies import Policy, make_policy
from fieldste.scenarios import Scenario, generate_scenarios, read_scenarios
from mission.config import MissionConfig
from mission.failsafe import FailsafeArbiter, FailsafeInputs, Severity, Thresholds, Verdict, safe_heading
from mission.log import LOG_FORMAT, LogContents, MissionLog, file_sha256, software_version
from mission.phases import Action, Inputs, MissionState, Phase, Timing, find_transition, step
from mission.replay import filter_from_log, filter_seed, make_filter

POSE_LOG_EVERY_S = 10.0
POSE_LOG_MOVED_M = 0.05
HEALTH_EVERY_S = 5.0


class SimulatedCrash(RuntimeError):
    """Raised by ``crash_after_steps``: the process 'dies' after that many moves (tests of resume)."""


# ------------------------------------------------------------------------------------------------ the rig


@dataclass
class Rig:
    """The drivers of one mission, what they run on, and the simulated truth (sim/hil)."""

    kind: str
    clock: Clock
    base: RobotBase
    gas: GasSensor
    pose: PoseSource
    identities: Dict[str, str]
    scenario: Optional[Scenario] = None
    world: Any = None
    session_alive: Callable[[], bool] = lambda: True
    emulators: List[Any] = field(default_factory=list)   # started; stopped by close() (kept for inspection)
    _open: bool = False
    _emulators_stopped: bool = False

    def open(self, arm: bool = True) -> None:
        """Open the pose source, the sensor and the base (in that order) and arm the base."""
        try:
            self.pose.open()
            self.gas.open()
            self.base.open()
            if arm:
                self.base.arm()
        except BaseException:
            self.close()
            raise
        self._open = True

    def close(self) -> None:
        """Close the drivers (the base stops first), then stop the emulators. Idempotent."""
        for drv in (self.base, self.gas, self.pose):
            try:
                drv.close()
            except Exception:  # best effort: closing must reach the emulators
                pass
        if not self._emulators_stopped:
            self._emulators_stopped = True
            for em in reversed(self.emulators):
                try:
                    em.stop()
                except Exception:
                    pass
        self._open = False

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def scenario_for(cfg: MissionConfig, env: EnvConfig) -> Scenario:
    """The simulated scenario: from ``drivers.sim.scenario_file`` or drawn from the env config with the seed."""
    sc = cfg.drivers.sim
    if sc.scenario_file:
        scs = read_scenarios(sc.scenario_file)
        if sc.scenario_index >= len(scs):
            raise ValueError(f"drivers.sim.scenario_index {sc.scenario_index}: {sc.scenario_file} holds "
                             f"{len(scs)} scenarios")
        scenario = scs[sc.scenario_index]
    else:
        scenario = generate_scenarios(env, sc.scenario_index + 1, cfg.seed)[sc.scenario_index]
    scenario.check_inside(env)
    return scenario


def known_plume(cfg: MissionConfig, scenario: Optional[Scenario]) -> Dict[str, float]:
    """The plume parameters the filter assumes: the simulated scenario's, or the configured ones (real)."""
    if cfg.drivers.kind in ("sim", "hil") and scenario is not None:
        return {"tau_s": scenario.tau_s, "D_m2_s": scenario.D_m2_s, "V_m_s": scenario.V_m_s,
                "chi_deg": scenario.chi_deg}
    if cfg.plume is None:
        raise ValueError("plume: the mission needs the plume parameters (tau_s, D_m2_s, V_m_s, chi_deg)")
    return dataclasses.asdict(cfg.plume)


def build_rig(cfg: MissionConfig, env: EnvConfig, start_pose: Optional[Tuple[float, float, float]] = None,
              start_s: float = 0.0) -> Rig:
    """The drivers for ``cfg.drivers.kind`` (nothing is opened; hil emulators are started). ``start_pose`` and
    ``start_s`` place the simulated robot and clock where a resumed mission left off."""
    kind = cfg.drivers.kind
    if kind == "sim":
        return _sim_rig(cfg, env, start_pose, start_s)
    if kind == "hil":
        return _hil_rig(cfg, env, start_pose)
    return _real_rig(cfg)


def _world(cfg: MissionConfig, env: EnvConfig, start_pose):
    from sim.world import PlumeWorld
    scenario = scenario_for(cfg, env)
    s = cfg.drivers.sim
    world = PlumeWorld(scenario, background_ppm=s.background_ppm, temperature_c=s.temperature_c)
    if start_pose is not None:
        world.robot.set(*start_pose)
    return scenario, world


def _sim_rig(cfg: MissionConfig, env: EnvConfig, start_pose, start_s: float = 0.0) -> Rig:
    from sim.clock import SimClock
    from sim.sim_drivers import SimBase, SimGasSensor, SimPoseSource
    scenario, world = _world(cfg, env, start_pose)
    s = cfg.drivers.sim
    clock = SimClock(start_s=start_s, max_dt_s=0.05)
    base = SimBase(world, clock, max_linear_mps=s.max_linear_mps, max_angular_radps=s.max_angular_radps)
    gas = SimGasSensor(world, clock, env.sensor.sigma_env, env.sensor.beta,
                       rng=np.random.default_rng([cfg.seed, 2, 0 if start_pose is None else 1]),
                       clip_at_zero=False, interval_s=s.gas_interval_s, tau63_s=s.gas_tau63_s)
    pose = SimPoseSource(world, clock, noise_std_m=s.pose_noise_std_m, rate_hz=s.pose_rate_hz,
                         stale_after_s=cfg.failsafe.pose_max_age_s,
                         rng=np.random.default_rng([cfg.seed, 3]))
    ident = {"base": "sim.sim_drivers.SimBase", "gas": f"sim.sim_drivers.SimGasSensor interval {s.gas_interval_s} s",
             "pose": f"sim.sim_drivers.SimPoseSource {s.pose_rate_hz} Hz", "clock": "sim.clock.SimClock"}
    return Rig("sim", clock, base, gas, pose, ident, scenario, world)


def _hil_rig(cfg: MissionConfig, env: EnvConfig, start_pose) -> Rig:
    from drivers.limo.driver import LimoBase
    from drivers.scd30.driver import SCD30Sensor
    from drivers.zenoh_pose import ZenohPoseSource
    from drivers.zenoh_session import free_tcp_port, loopback_pair
    from sim.limo_emulator import LimoEmulator
    from sim.pose_publisher import PosePublisher
    from sim.scd30_emulator import SCD30Emulator, plume_co2_source
    scenario, world = _world(cfg, env, start_pose)
    h, d = cfg.drivers.hil, cfg.drivers
    clock = MonotonicClock()
    emulators: List[Any] = []
    try:
        limo = LimoEmulator(world.robot, rate_hz=h.limo_rate_hz)
        limo_port = limo.start()
        emulators.append(limo)
        source = plume_co2_source(world, env.sensor.sigma_env, env.sensor.beta,
                                  np.random.default_rng([cfg.seed, 2]), clip_at_zero=False)
        scd = SCD30Emulator(source, rng=np.random.default_rng([cfg.seed, 4]), tau63_s=h.scd30_tau63_s,
                            repeatability_ppm=h.scd30_repeatability_ppm, temperature_c=cfg.drivers.sim.temperature_c,
                            interval_s=h.scd30_interval_s, speedup=h.scd30_speedup, boot_time_s=h.scd30_boot_s)
        scd_port = scd.start()
        emulators.append(scd)
        port = h.zenoh_port or free_tcp_port()
        pub_cfg, sub_cfg = loopback_pair(port)
        pub = PosePublisher(pub_cfg, world.robot, key="Odometry", rate_hz=h.pose_rate_hz)
        pub.start()
        emulators.append(pub)
    except BaseException:
        for em in reversed(emulators):
            em.stop()
        raise
    base = LimoBase(limo_port, baudrate=d.limo.baudrate, clock=clock, open_timeout_s=d.limo.open_timeout_s,
                    stream_hz=d.limo.stream_hz, status_timeout_s=d.limo.status_timeout_s)
    gas = SCD30Sensor(scd_port, clock=clock, interval_s=h.scd30_interval_s, pressure_mbar=d.scd30.pressure_mbar,
                      response_timeout_s=d.scd30.response_timeout_s, open_timeout_s=d.scd30.open_timeout_s,
                      retries=d.scd30.retries, poll_s=d.scd30.poll_s, boot_s=min(d.scd30.open_timeout_s, 2.0))
    pose = ZenohPoseSource(sub_cfg, key="Odometry", clock=clock, open_timeout_s=5.0,
                           stale_after_s=cfg.failsafe.pose_max_age_s)
    ident = {"base": f"drivers.limo.LimoBase on emulator pty {limo_port}",
             "gas": f"drivers.scd30.SCD30Sensor on emulator pty {scd_port} (tau63 {h.scd30_tau63_s} s, "
                    f"interval {h.scd30_interval_s} s / speedup {h.scd30_speedup})",
             "pose": f"drivers.zenoh_pose.ZenohPoseSource Odometry via {sub_cfg.describe()}",
             "clock": "MonotonicClock"}
    return Rig("hil", clock, base, gas, pose, ident, scenario, world, session_alive=_alive_fn(pose),
               emulators=emulators)


def _alive_fn(pose) -> Callable[[], bool]:
    def alive() -> bool:
        try:
            return bool(pose.publisher_alive())
        except DriverError:
            return False
    return alive


def _real_rig(cfg: MissionConfig) -> Rig:
    from drivers.limo.driver import LimoBase
    from drivers.scd30 import make_scd30
    from drivers.zenoh_pose import ZenohPoseSource
    d = cfg.drivers
    clock = MonotonicClock()
    assert d.limo.url and d.scd30.url and d.pose is not None   # validated by the config
    base = LimoBase(d.limo.url, baudrate=d.limo.baudrate, clock=clock, open_timeout_s=d.limo.open_timeout_s,
                    stream_hz=d.limo.stream_hz, status_timeout_s=d.limo.status_timeout_s)
    gas, gas_ident = make_scd30(d.scd30.bus, d.scd30.url, clock=clock, interval_s=d.scd30.interval_s,
                                pressure_mbar=d.scd30.pressure_mbar, response_timeout_s=d.scd30.response_timeout_s,
                                open_timeout_s=d.scd30.open_timeout_s, retries=d.scd30.retries, poll_s=d.scd30.poll_s)
    pose = ZenohPoseSource.from_config(d.pose, clock=clock)
    ident = {"base": f"drivers.limo.LimoBase {d.limo.url} @ {d.limo.baudrate}",
             "gas": gas_ident,
             "pose": f"drivers.zenoh_pose.ZenohPoseSource {d.pose.key} via {d.pose.session.describe()}",
             "clock": "MonotonicClock"}
    return Rig("real", clock, base, gas, pose, ident, session_alive=_alive_fn(pose))


def make_mission_policy(cfg: MissionConfig, env: EnvConfig) -> Tuple[Policy, Dict[str, Any]]:
    """The configured policy (an ONNX model is loaded and checked now) and its log description."""
    pc = cfg.policy
    if pc.name == "onnx":
        from fieldste.onnx_policy import OnnxPolicy
        pol = OnnxPolicy(pc.model_path, env, rng=np.random.default_rng([cfg.seed, 5]))  # type: ignore[arg-type]
        return pol, {"name": "onnx", "model_path": str(pc.model_path), "model_sha256": file_sha256(pc.model_path),
                     "output": pol.output_kind}
    pol = make_policy(pc.name, env, n_headings=pc.n_headings)
    return pol, {"name": pc.name, "n_headings": pc.n_headings, "model_path": None, "model_sha256": None}


# ------------------------------------------------------------------------------------------------ results


@dataclass(frozen=True)
class MissionResult:
    reason: str                      # converged, step_limit, abort, failsafe, estop, crashed
    detail: str
    success: Optional[bool]          # None without a known truth (the real robot)
    converged: bool
    estimate_xyq: Tuple[float, float, float]
    std_xy_m: float
    error_m: Optional[float]
    steps: int
    travel_m: float
    decision_ms_median: Optional[float]
    n_measurements: int
    log_path: str

    def summary(self) -> Dict[str, Any]:
        """The demo's summary.json keys."""
        return {"success": self.success, "estimate_xyq": list(self.estimate_xyq), "error_m": self.error_m,
                "steps": self.steps, "travel_m": self.travel_m, "decision_ms_median": self.decision_ms_median}


@dataclass
class ResumePoint:
    """What an interrupted mission's log says about where it was."""

    measurements: List[Tuple[float, float, float]]
    steps: int
    travel_m: float
    background_ppm: Optional[float]
    last_pose: Optional[Tuple[float, float, float]]
    decision_ms: List[float]
    log: LogContents


@dataclass
class _Flags:
    """What the runner has done in the current phase (reset on every transition)."""

    sample_ready: bool = False
    filter_updated: bool = False
    converged: bool = False
    move_done: bool = False


# ------------------------------------------------------------------------------------------------ the runner


class MissionRunner:
    """Runs one mission on a :class:`Rig` (opened and closed by :meth:`run`)."""

    def __init__(self, cfg: MissionConfig, rig: Rig, log: MissionLog, *, env: Optional[EnvConfig] = None,
                 policy: Optional[Policy] = None, policy_info: Optional[Dict[str, Any]] = None,
                 telemetry: Any = None, progress: Optional[Callable[[str, Dict[str, Any]], None]] = None,
                 resume: Optional[ResumePoint] = None, crash_after_steps: Optional[int] = None):
        self.cfg = cfg
        self.env = env if env is not None else cfg.env_config()
        self.rig = rig
        self.clock = rig.clock
        self.log = log
        if policy is None:
            policy, policy_info = make_mission_policy(cfg, self.env)
        self.policy = policy
        self.policy_info = policy_info or {"name": getattr(policy, "name", type(policy).__name__)}
        self.telemetry = telemetry
        self.progress = progress
        self.resume = resume
        self.crash_after_steps = crash_after_steps
        self.plume = known_plume(cfg, rig.scenario)
        self.seed_seq = filter_seed(cfg.seed)
        self.pf: ParticleFilter = make_filter(self.env, self.plume, self.seed_seq)
        self.timing = Timing(cfg.sampling.settle_s, cfg.sampling.recovery_s, self.env.max_steps)
        self.arbiter = FailsafeArbiter(Thresholds.from_config(cfg.failsafe, self.env.area_m, self.env.max_steps))
        self.flags = _Flags()
        self.sensor_errors = 0
        self.samples_read = 0
        self.background_samples: List[float] = []
        self.background_ppm: Optional[float] = None
        self.pending: List[GasSample] = []
        self.measurement: Optional[Dict[str, Any]] = None
        self.position: Optional[Tuple[float, float, float]] = None
        self.travel_m = 0.0
        self.decision_ms: List[float] = []
        self.update_ms = 0.0
        self.last_z = math.nan
        self.no_safe_heading = False
        self.verdict = Verdict(Severity.NONE, (), ())
        self.state: Optional[MissionState] = None
        self.result: Optional[MissionResult] = None
        self._last_base_ok = -math.inf
        self._last_health_s = -math.inf
        self._last_pose_log: Optional[Tuple[float, float, float]] = None
        self._cmd_lock = threading.Lock()
        self._abort = False
        self._pause = False
        self.t_start = self.clock.now()
        if cfg.sampling.background == "fixed":
            self.background_ppm = cfg.sampling.background_ppm

    # --- operator commands (thread-safe; also fed from telemetry)

    def command(self, name: str) -> None:
        """``abort``, ``pause`` or ``resume``."""
        if name not in ("abort", "pause", "resume"):
            raise ValueError(f"unknown command {name!r}; commands are abort, pause, resume")
        with self._cmd_lock:
            if name == "abort":
                self._abort = True
            else:
                self._pause = name == "pause"
        if self.log.is_open:
            self.log.write("command", self.clock.now(), command=name)

    # --- resume

    @staticmethod
    def resume_point(log: LogContents) -> ResumePoint:
        """Read where an interrupted mission was from its log."""
        _, _, meas = filter_from_log(log)
        moves = log.of("move")
        bg = log.last("background")
        pose = log.last("pose")
        last_pose = None if pose is None else (pose["x_m"], pose["y_m"], pose["yaw_rad"])
        dec = [r["decision_ms"] for r in log.of("decision") if r.get("decision_ms") is not None]
        return ResumePoint(meas, len(moves), float(sum(m.get("travelled_m", 0.0) for m in moves)),
                           None if bg is None else float(bg["background_ppm"]), last_pose, dec, log)

    # --- the loop

    def run(self) -> MissionResult:
        now = self.clock.now()
        if self.resume is None:
            self._write_header()
            state = MissionState.initial(now, self.timing)
        else:
            state = self._restore(now)
        self.state = state
        try:
            self.rig.open()
        except (DriverError, OSError) as exc:
            self.log.write("startup_failed", self.clock.now(), error=f"{type(exc).__name__}: {exc}")
            raise
        try:
            self.log.write("drivers_open", self.clock.now(), drivers=self.rig.identities)
            self._log_phase(None, state, "start" if self.resume is None else "resume")
            self._loop()
        except SimulatedCrash:
            raise
        except BaseException as exc:
            self._emergency_stop(exc)
            raise
        finally:
            self.rig.close()
        assert self.result is not None
        return self.result

    def _loop(self) -> None:
        while True:
            now = self.clock.now()
            self._poll_telemetry()
            verdict = self._check_failsafes(now)
            with self._cmd_lock:
                abort = self._abort
            inputs = Inputs(severity=verdict.severity, failsafe=verdict.text, abort=abort,
                            background_ready=self._background_ready(), sample_ready=self.flags.sample_ready,
                            filter_updated=self.flags.filter_updated, converged=self.flags.converged,
                            move_done=self.flags.move_done)
            old = self.state
            assert old is not None
            row = find_transition(old, now, inputs)
            new, actions = step(old, now, inputs)
            self.state = new
            if row is not None:
                self._on_transition(old, new, row.event, now)
                self.flags = _Flags()
            for a in actions:
                self._do(a)
            if new.done:
                return
            if actions == (Action.WAIT,):
                self._wait()

    # --- observation and failsafes

    def _check_failsafes(self, now: float) -> Verdict:
        rig = self.rig
        try:
            age = float(rig.pose.age_s())
        except DriverError:
            age = math.inf
        xy = None
        if math.isfinite(age):
            try:
                p = rig.pose.latest()
                xy = (p.x_m, p.y_m)
                self.position = (p.x_m, p.y_m, p.yaw_rad)
                self._maybe_log_pose(now)
            except DriverError:
                pass
        estop, faults = False, ()
        try:
            st = rig.base.status()
            self._last_base_ok = st.stamp_s
            estop, faults = st.estop, tuple(st.faults)
        except DriverError:
            pass
        try:
            alive = bool(rig.session_alive())
        except Exception:
            alive = False
        with self._cmd_lock:
            pause = self._pause
        steps = self.state.steps if self.state is not None else 0
        inp = FailsafeInputs(pose_age_s=age, pose_xy_m=xy, sensor_errors=self.sensor_errors,
                             base_status_age_s=max(0.0, now - self._last_base_ok), base_estop=estop,
                             base_faults=faults, session_alive=alive, steps=steps,
                             no_safe_heading=self.no_safe_heading, operator_pause=pause)
        v = self.arbiter.update(now, inp)
        for ev in v.events:
            self.log.write("failsafe", now, name=ev.name, severity=ev.severity.name, previous=ev.previous.name,
                           detail=ev.detail)
        if v.events or v.severity != self.verdict.severity or now - self._last_health_s >= HEALTH_EVERY_S:
            self._last_health_s = now
            self._tel("publish_health", v.severity, conditions=list(self.arbiter.active()),
                      drivers={"pose": "stale" if not age <= self.cfg.failsafe.pose_max_age_s else "ok",
                               "base": "estop" if estop else ("fault" if faults else "ok"),
                               "gas": f"errors {self.sensor_errors}" if self.sensor_errors else "ok"})
        self.verdict = v
        return v

    def _maybe_log_pose(self, now: float, force: bool = False) -> None:
        if self.position is None:
            return
        x, y, yaw = self.position
        last = self._last_pose_log
        if (force or last is None or math.hypot(x - last[1], y - last[2]) > POSE_LOG_MOVED_M
                or now - last[0] >= POSE_LOG_EVERY_S):
            self.log.write("pose", now, x_m=x, y_m=y, yaw_rad=yaw)
            self._last_pose_log = (now, x, y)
            self._tel("publish_pose", x, y, yaw)

    # --- actions

    def _do(self, a: Action) -> None:
        if a is Action.WAIT:
            return
        if a is Action.READ_BACKGROUND:
            self._read_background()
        elif a is Action.TAKE_SAMPLE:
            self._take_sample()
        elif a is Action.UPDATE_FILTER:
            self._update_filter()
        elif a is Action.MOVE:
            self._move()
        elif a is Action.STOP_BASE:
            self._safe_call("stop", self.rig.base.stop)
        elif a is Action.DISARM:
            self._safe_call("disarm", self.rig.base.disarm)
        elif a is Action.FINISH:
            self._finish()

    def _safe_call(self, what: str, fn: Callable[[], None]) -> None:
        try:
            fn()
        except DriverError as exc:
            self.log.write("driver_error", self.clock.now(), action=what, error=f"{type(exc).__name__}: {exc}")

    def _wait(self) -> None:
        """A tick with nothing due; in HOLD after sensor errors, probe the sensor so the condition can clear."""
        st = self.state
        if st is not None and st.phase is Phase.HOLD and self.sensor_errors > 0:
            if self._read_one("HOLD") is not None:
                return
        self.clock.sleep(self.cfg.sampling.tick_s)

    def _read_one(self, phase: str) -> Optional[GasSample]:
        """One sensor read, logged; errors are counted (consecutive) and logged."""
        try:
            s = self.rig.gas.read(self.cfg.sampling.read_timeout_s)
        except DriverError as exc:
            self.sensor_errors += 1
            self.log.write("sensor_error", self.clock.now(), phase=phase, consecutive=self.sensor_errors,
                           error=f"{type(exc).__name__}: {exc}")
            self.clock.sleep(self.cfg.sampling.tick_s)
            return None
        self.sensor_errors = 0
        self.samples_read += 1
        pos = self.position
        self.log.write("sample", self.clock.now(), phase=phase, stamp_s=s.stamp_s, co2_ppm=s.co2_ppm,
                       temperature_c=s.temperature_c, humidity_rh=s.humidity_rh,
                       x_m=None if pos is None else pos[0], y_m=None if pos is None else pos[1])
        return s

    def _background_ready(self) -> bool:
        if self.cfg.sampling.background == "fixed" or self.background_ppm is not None:
            return True
        return len(self.background_samples) >= self.cfg.sampling.background_min_samples

    def _read_background(self) -> None:
        if self.cfg.sampling.background == "fixed" or (self.resume is not None and self.background_ppm is not None):
            self.clock.sleep(self.cfg.sampling.tick_s)
            return
        s = self._read_one("SETTLE")
        if s is not None:
            self.background_samples.append(s.co2_ppm)

    def _take_sample(self) -> None:
        n = self.cfg.sampling.samples_to_average
        while len(self.pending) < n:
            s = self._read_one("SENSE")
            if s is None:
                return                      # retried next tick (the failsafes see the error count)
            self.pending.append(s)
        samples, self.pending = self.pending, []
        pos = self.position
        if pos is None:
            p = self.rig.pose.latest()
            pos = (p.x_m, p.y_m, p.yaw_rad)
        self.measurement = {"x_m": pos[0], "y_m": pos[1], "yaw_rad": pos[2],
                            "raw_ppm": [s.co2_ppm for s in samples],
                            "stamp_s": [s.stamp_s for s in samples],
                            "mean_ppm": float(np.mean([s.co2_ppm for s in samples])),
                            "temperature_c": float(np.mean([s.temperature_c for s in samples]))}
        self.flags.sample_ready = True

    def convert(self, mean_ppm: float, temperature_c: Optional[float]) -> Tuple[float, float, float]:
        """(excess ppm, factor, z mg/m^3): (reading - background) x factor, floored at 0 if the env clips."""
        assert self.background_ppm is not None
        excess = mean_ppm - self.background_ppm
        factor = self.cfg.conversion.factor(temperature_c)
        z = excess * factor
        if self.env.sensor.clip_at_zero:
            z = max(z, 0.0)
        return excess, factor, z

    def _update_filter(self) -> None:
        m = self.measurement
        assert m is not None
        excess, factor, z = self.convert(m["mean_ppm"], m["temperature_c"])
        t0 = time.perf_counter()
        est = self.pf.update(m["x_m"], m["y_m"], z)
        converged = self.pf.converged
        self.update_ms = (time.perf_counter() - t0) * 1e3
        now = self.clock.now()
        n = self.pf.n_measurements
        self.log.write("measurement", now, n=n, step=self.state.steps if self.state else 0, x_m=m["x_m"],
                       y_m=m["y_m"], yaw_rad=m["yaw_rad"], raw_ppm=m["raw_ppm"], sample_stamp_s=m["stamp_s"],
                       mean_ppm=m["mean_ppm"], temperature_c=m["temperature_c"],
                       background_ppm=self.background_ppm, excess_ppm=excess, factor_mg_m3_per_ppm=factor,
                       z_mg_m3=z)
        cov = np.array(est.cov)
        std = [float(math.sqrt(max(cov[i, i], 0.0))) for i in range(3)]
        self.log.write("filter", now, n=n, mean_xyq=list(est.mean_xyq), std_xyq=std, std_xy_m=est.std_xy_m,
                       cov=[list(r) for r in est.cov], n_resamples=self.pf.n_resamples, converged=converged,
                       update_ms=self.update_ms)
        self._tel("publish_reading", m["mean_ppm"], self.background_ppm, z, m["x_m"], m["y_m"])
        self._tel("publish_estimate", est.mean_xyq, std, self.pf.particles, self.pf.weights,
                  std_xy_m=est.std_xy_m, converged=converged)
        self.last_z = z
        self.flags.filter_updated = True
        self.flags.converged = converged

    def _move(self) -> None:
        st = self.state
        assert st is not None and self.measurement is not None
        pos = (self.measurement["x_m"], self.measurement["y_m"])
        t0 = time.perf_counter()
        h = float(self.policy.act(self.pf, pos))
        policy_ms = (time.perf_counter() - t0) * 1e3
        decision_ms = self.update_ms + policy_ms
        fs = self.cfg.failsafe
        safe = safe_heading(pos, h, self.env.step_m, self.env.area_m, fs.geofence_margin_m)
        now = self.clock.now()
        step_no = st.steps + 1
        if safe is None:
            self.no_safe_heading = True
            self.log.write("decision", now, step=step_no, heading_rad=None, policy_heading_rad=h, corrected=False,
                           policy_ms=policy_ms, update_ms=self.update_ms, decision_ms=decision_ms)
            return
        corrected = abs(math.atan2(math.sin(safe - h), math.cos(safe - h))) > 1e-9
        self.decision_ms.append(decision_ms)
        self.log.write("decision", now, step=step_no, heading_rad=safe, policy_heading_rad=h, corrected=corrected,
                       policy_ms=policy_ms, update_ms=self.update_ms, decision_ms=decision_ms)
        if corrected:
            self.log.write("failsafe", now, name="heading_out_of_area", severity=Severity.WARN.name,
                           previous=Severity.NONE.name,
                           detail=f"policy heading {math.degrees(h):.1f} deg leaves the area from "
                                  f"({pos[0]:.2f}, {pos[1]:.2f}); using {math.degrees(safe):.1f} deg")
        self._tel("publish_decision", safe, decision_ms, step=step_no, policy=self.policy_info.get("name", ""),
                  adjusted=corrected)
        if self.progress is not None:
            est = self.pf.estimate()
            self.progress("decision", {"step": step_no, "max_steps": self.env.max_steps, "x_m": pos[0],
                                       "y_m": pos[1], "z_mg_m3": self.last_z, "estimate_xyq": est.mean_xyq,
                                       "std_xy_m": est.std_xy_m, "heading_rad": safe, "corrected": corrected,
                                       "decision_ms": decision_ms, "t_s": now - self.t_start})
        self._ensure_armed()
        try:
            res = move_step(self.rig.base, self.rig.pose, safe, self.env.step_m, self.clock, self.cfg.motion)
            self.log.write("move", self.clock.now(), step=step_no, ok=res.ok, reason=res.reason,
                           start_xy_m=list(res.start_xy_m), end_xy_m=list(res.end_xy_m),
                           travelled_m=res.travelled_m, duration_s=res.duration_s)
            travelled = res.travelled_m if math.isfinite(res.travelled_m) else 0.0
        except DriverError as exc:
            self.log.write("move", self.clock.now(), step=step_no, ok=False, reason="driver_error",
                           error=f"{type(exc).__name__}: {exc}", travelled_m=0.0)
            travelled = 0.0
        self.travel_m += travelled
        self.flags.move_done = True
        self.no_safe_heading = False
        self._check_failsafes(self.clock.now())
        self._maybe_log_pose(self.clock.now(), force=True)
        if self.crash_after_steps is not None and step_no >= self.crash_after_steps:
            raise SimulatedCrash(f"simulated crash after {step_no} moves")

    def _ensure_armed(self) -> None:
        """Re-arm after a HOLD in which the base disarmed itself (a device fault that cleared)."""
        try:
            if not self.rig.base.status().armed:
                self.rig.base.arm()
                self.log.write("rearmed", self.clock.now())
        except DriverError as exc:
            self.log.write("driver_error", self.clock.now(), action="arm", error=f"{type(exc).__name__}: {exc}")

    # --- transitions and the end

    def _on_transition(self, old: MissionState, new: MissionState, event: str, now: float) -> None:
        if old.phase is Phase.SETTLE and new.phase is Phase.SENSE and self.background_ppm is None:
            vals = np.array(self.background_samples, float)
            self.background_ppm = float(np.median(vals))        # robust to a stray reading (issue 9)
            self.log.write("background", now, background_ppm=self.background_ppm, n=int(vals.size),
                           std_ppm=float(vals.std()) if vals.size > 1 else 0.0, source="settle")
        elif old.phase is Phase.SETTLE and new.phase is Phase.SENSE and self.resume is None:
            self.log.write("background", now, background_ppm=self.background_ppm, n=0, std_ppm=0.0, source="fixed")
        if new.phase is Phase.SENSE:
            self.pending = []          # a reading is only made of samples taken after this arrival
        self._log_phase(old, new, event)

    def _log_phase(self, old: Optional[MissionState], new: MissionState, event: str) -> None:
        now = self.clock.now()
        self.log.write("phase", now, phase=new.phase.value, previous=None if old is None else old.phase.value,
                       event=event, steps=new.steps, reason=new.reason, detail=new.detail)
        w, h = self.env.area_m
        self._tel("publish_phase", new.phase.value, step=new.steps, reason=new.reason or event,
                  area_m=(0.0, w, 0.0, h))
        if self.progress is not None:
            self.progress("phase", {"phase": new.phase.value, "event": event, "steps": new.steps,
                                    "detail": new.detail, "t_s": now - self.t_start})

    def _finish(self) -> None:
        st = self.state
        assert st is not None
        est = self.pf.estimate()
        converged = self.pf.converged and self.pf.n_measurements > 0
        error = None
        success: Optional[bool] = None
        sc = self.rig.scenario
        if sc is not None:
            error = float(math.hypot(est.mean_xyq[0] - sc.source_xy_m[0], est.mean_xyq[1] - sc.source_xy_m[1]))
            ok, _ = outcome(False, converged, error, self.env.success_radius_m)
            success = bool(ok and st.reason in ("converged", "step_limit"))
        med = float(np.median(self.decision_ms)) if self.decision_ms else None
        self.result = MissionResult(reason=st.reason or "unknown", detail=st.detail, success=success,
                                    converged=converged, estimate_xyq=tuple(float(v) for v in est.mean_xyq),
                                    std_xy_m=est.std_xy_m, error_m=error, steps=st.steps, travel_m=self.travel_m,
                                    decision_ms_median=med, n_measurements=self.pf.n_measurements,
                                    log_path=str(self.log.path))
        self.log.write("result", self.clock.now(), reason=self.result.reason, detail=st.detail, success=success,
                       converged=converged, estimate_xyq=list(self.result.estimate_xyq), std_xy_m=est.std_xy_m,
                       cov=[list(r) for r in est.cov], error_m=error, steps=st.steps, travel_m=self.travel_m,
                       decision_ms_median=med, n_measurements=self.pf.n_measurements,
                       samples_read=self.samples_read,
                       true_source_xy_m=None if sc is None else list(sc.source_xy_m),
                       true_q_mg_s=None if sc is None else sc.q_mg_s)
        if self.progress is not None:
            self.progress("result", dataclasses.asdict(self.result))

    def _emergency_stop(self, exc: BaseException) -> None:
        try:
            self.rig.base.stop()
        except Exception:
            pass
        try:
            self.log.write("crashed", self.clock.now(), error=f"{type(exc).__name__}: {exc}")
        except Exception:
            pass

    # --- header and resume

    def _write_header(self) -> None:
        sc = self.rig.scenario
        self.log.write("header", self.clock.now(), format=LOG_FORMAT, version=software_version(),
                       python=platform.python_version(), numpy=np.__version__, robot_id=self.cfg.robot_id,
                       config=to_dict(self.cfg), env=to_dict(self.env), policy=self.policy_info,
                       drivers=self.rig.identities, driver_kind=self.rig.kind, seed=self.cfg.seed,
                       filter_seed=self.seed_seq, plume=self.plume,
                       conversion=to_dict(self.cfg.conversion),
                       truth=None if sc is None else {"scenario": sc.to_json()})

    def _restore(self, now: float) -> MissionState:
        rp = self.resume
        assert rp is not None
        for x, y, z in rp.measurements:
            self.pf.update(x, y, z)
        self.travel_m = rp.travel_m
        self.decision_ms = list(rp.decision_ms)
        if rp.background_ppm is not None:
            self.background_ppm = rp.background_ppm
        phase = Phase.SENSE if self.background_ppm is not None else Phase.SETTLE
        self.log.write("resume", now, measurements_replayed=len(rp.measurements), steps=rp.steps,
                       travel_m=rp.travel_m, background_ppm=self.background_ppm, phase=phase.value,
                       last_pose=None if rp.last_pose is None else list(rp.last_pose),
                       estimate_xyq=list(self.pf.estimate().mean_xyq) if rp.measurements else None,
                       torn_bytes_dropped=self.log.torn_bytes_dropped, log_truncated=rp.log.truncated)
        return MissionState.initial(now, self.timing, phase=phase, steps=rp.steps)

    # --- telemetry

    def _tel(self, method: str, *args: Any, **kwargs: Any) -> None:
        if self.telemetry is None:
            return
        try:
            getattr(self.telemetry, method)(*args, **kwargs)
        except Exception as exc:  # telemetry never stops a mission
            self.log.write("telemetry_error", self.clock.now(), method=method, error=f"{type(exc).__name__}: {exc}")

    def _poll_telemetry(self) -> None:
        if self.telemetry is None:
            return
        try:
            cmds = self.telemetry.poll_commands()
        except Exception:
            return
        for c in cmds:
            self.command(c)


# ------------------------------------------------------------------------------------------------ CLI entry points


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


def open_telemetry(cfg: MissionConfig, clock: Clock):
    """The mission's :class:`mission.telemetry.Telemetry`, its :class:`mission.ros2_out.Ros2Out`, both in a
    :class:`mission.ros2_out.TelemetryTee`, or None when both are disabled."""
    tc = cfg.telemetry
    tel = None
    if tc.enabled:
        from mission.telemetry import Telemetry
        tel = Telemetry(tc.session, cfg.robot_id, commands_enabled=tc.remote_commands,
                        command_key=tc.command_key, clock=clock, acl_file=tc.acl_file)
    if cfg.ros2_out.enabled:       # estimate and path for RViz 2 through zenoh-bridge-ros2dds
        from mission.ros2_out import TelemetryTee, open_ros2_out
        try:
            ros = open_ros2_out(cfg)
        except BaseException:
            if tel is not None:
                tel.close()
            raise
        tel = ros if tel is None else TelemetryTee(tel, ros)
    return tel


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
