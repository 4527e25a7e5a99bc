"""Conformance checks per role, in the spirit of Gymnasium's ``check_env``.

Each check takes an UNOPENED driver and its clock, runs the lifecycle contract of drivers.interfaces and
raises ``AssertionError`` with a clear message on the first violation. The driver is always closed at the end.
They are safe on real hardware: :func:`check_base` commands at most ``speed_mps`` (2 cm/s) for ``move_s``
(0.5 s), about 1 cm of travel, then stops.
"""

from __future__ import annotations

import math
from typing import Callable, Type

from drivers.errors import DriverStateError
from drivers.interfaces import BaseStatus, Clock, GasSample, GasSensor, Pose2D, PoseSource, RobotBase

MAX_CHECK_TRAVEL_M = 0.05
_EPS_S = 1e-9


def _fail(what: str, msg: str) -> AssertionError:
    return AssertionError(f"{what}: {msg}")


def _expect_state_error(what: str, fn: Callable[[], object], when: str) -> None:
    try:
        fn()
    except DriverStateError:
        return
    except Exception as exc:
        raise _fail(what, f"{when} must raise DriverStateError, raised {type(exc).__name__}: {exc}") from exc
    raise _fail(what, f"{when} must raise DriverStateError, but it returned")


def _check_type(what: str, obj: object, cls: Type) -> None:
    if type(obj) is not cls:
        raise _fail(what, f"must return {cls.__name__}, got {type(obj).__name__}: {obj!r}")


def _check_finite(what: str, obj: object, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _fail(what, f"{n} must be a finite number, got {v!r}")


def _check_stamp(what: str, stamp_s: float, t_lo: float, clock: Clock) -> None:
    t_hi = clock.now()
    if not (t_lo - _EPS_S <= stamp_s <= t_hi + _EPS_S):
        raise _fail(what, f"stamp_s {stamp_s!r} is not on the driver clock: expected it within "
                          f"[{t_lo!r}, {t_hi!r}] (since open started)")


def _check_protocol(what: str, drv: object, proto: type) -> None:
    if not isinstance(drv, proto):
        raise _fail(what, f"{type(drv).__name__} does not implement {proto.__name__}")
    for m in ("__enter__", "__exit__"):
        if not hasattr(drv, m):
            raise _fail(what, f"{type(drv).__name__} is not a context manager (no {m})")


def _check_close(what: str, drv, after_close: Callable[[], object], call: str) -> None:
    try:
        drv.close()
        drv.close()
    except Exception as exc:
        raise _fail(what, f"close() must be idempotent; the second call raised {type(exc).__name__}: {exc}") \
            from exc
    _expect_state_error(what, after_close, f"{call} after close()")


def _close_quietly(drv) -> None:
    try:
        drv.close()
    except Exception:  # best effort: the check has already passed or failed
        pass


def check_base(base: RobotBase, clock: Clock, speed_mps: float = 0.02, move_s: float = 0.5,
               settle_s: float = 1.0, tick_s: float = 0.05) -> None:
    """Lifecycle contract of a :class:`RobotBase`: refuse motion before open and arm, report a sane
    :class:`BaseStatus`, accept a tiny command once armed, stop, refuse motion after disarm, close twice."""
    what = f"check_base({type(base).__name__})"
    if abs(speed_mps) * move_s > MAX_CHECK_TRAVEL_M:
        raise ValueError(f"speed_mps * move_s = {abs(speed_mps) * move_s} m exceeds {MAX_CHECK_TRAVEL_M} m")
    _check_protocol(what, base, RobotBase)

    def tiny_move() -> None:
        base.command_velocity(speed_mps, 0.0)

    _expect_state_error(what, tiny_move, "command_velocity() before open()")
    t0 = clock.now()
    try:
        base.open()
        st = base.status()
        _check_status(what, st, t0, clock)
        if st.armed:
            raise _fail(what, "status().armed is True right after open(); arming must be explicit")
        _expect_state_error(what, tiny_move, "command_velocity() before arm()")
        base.arm()
        st1 = base.status()
        _check_status(what, st1, t0, clock)
        if not st1.armed:
            raise _fail(what, "status().armed is False after arm()")
        for _ in range(max(1, int(math.ceil(move_s / tick_s - 1e-9)))):
            base.command_velocity(speed_mps, 0.0)  # resent every tick_s, as a watchdog expects
            clock.sleep(tick_s)
        base.stop()
        t_settle = clock.now() + settle_s
        st2 = base.status()
        while st2.moving and clock.now() < t_settle:
            clock.sleep(tick_s)
            st2 = base.status()
        _check_status(what, st2, t0, clock)
        if st2.moving:
            raise _fail(what, f"still moving {settle_s} s after stop(): {st2}")
        if not st2.stamp_s > st1.stamp_s:
            raise _fail(what, f"status() stamps must increase: {st1.stamp_s!r} then {st2.stamp_s!r} "
                              f"(a cached status?)")
        base.disarm()
        if base.status().armed:
            raise _fail(what, "status().armed is True after disarm()")
        _expect_state_error(what, tiny_move, "command_velocity() after disarm()")
        _check_close(what, base, base.status, "status()")
        _expect_state_error(what, lambda: base.command_velocity(0.0, 0.0), "command_velocity() after close()")
        _expect_state_error(what, base.arm, "arm() after close()")
    finally:
        _close_quietly(base)


def _check_status(what: str, st: BaseStatus, t0: float, clock: Clock) -> None:
    _check_type(f"{what} status()", st, BaseStatus)
    _check_finite(f"{what} status()", st, "stamp_s", "battery_v", "linear_mps", "angular_radps")
    _check_stamp(f"{what} status()", st.stamp_s, t0, clock)
    for n in ("armed", "estop", "moving"):
        if not isinstance(getattr(st, n), bool):
            raise _fail(what, f"status().{n} must be a bool, got {getattr(st, n)!r}")
    if isinstance(st.error_bits, bool) or not isinstance(st.error_bits, int) or st.error_bits < 0:
        raise _fail(what, f"status().error_bits must be a non-negative int, got {st.error_bits!r}")
    if not isinstance(st.faults, tuple) or not all(isinstance(f, str) for f in st.faults):
        raise _fail(what, f"status().faults must be a tuple of str, got {st.faults!r}")
    if st.battery_v < 0:
        raise _fail(what, f"status().battery_v is negative: {st.battery_v}")


def check_gas_sensor(sensor: GasSensor, clock: Clock, read_timeout_s: float = 5.0) -> None:
    """Lifecycle contract of a :class:`GasSensor`: read refused before open, two reads return fresh
    :class:`GasSample` s (stamps after each call started, increasing) with values in the SCD30's ranges, close
    twice, read refused after close."""
    what = f"check_gas_sensor({type(sensor).__name__})"
    _check_protocol(what, sensor, GasSensor)
    _expect_state_error(what, lambda: sensor.read(read_timeout_s), "read() before open()")
    t0 = clock.now()
    try:
        sensor.open()
        prev = None
        for i in range(2):
            t_call = clock.now()
            s = sensor.read(read_timeout_s)
            w = f"{what} read() #{i + 1}"
            _check_type(w, s, GasSample)
            _check_finite(w, s, "stamp_s", "co2_ppm")
            for n in ("temperature_c", "humidity_rh"):       # NaN: the sensor's value was invalid, CO2 is kept
                v = getattr(s, n)
                if isinstance(v, bool) or not isinstance(v, float) or math.isinf(v):
                    raise _fail(w, f"{n} must be a float, finite or NaN (invalid), got {v!r}")
            _check_stamp(w, s.stamp_s, t0, clock)
            if not s.stamp_s > t_call:
                raise _fail(w, f"stamp_s {s.stamp_s!r} is not after the call started at {t_call!r}: "
                               f"a sample taken before the call (cached?)")
            if prev is not None and not s.stamp_s > prev.stamp_s:
                raise _fail(w, f"stamps must increase across reads: {prev.stamp_s!r} then {s.stamp_s!r}")
            if not 0.0 <= s.co2_ppm <= 40000.0:
                raise _fail(w, f"co2_ppm {s.co2_ppm} is outside the sensor range [0, 40000]")
            if not (math.isnan(s.temperature_c) or -40.0 <= s.temperature_c <= 125.0):
                raise _fail(w, f"temperature_c {s.temperature_c} is outside [-40, 125]")
            if not (math.isnan(s.humidity_rh) or 0.0 <= s.humidity_rh <= 100.0):
                raise _fail(w, f"humidity_rh {s.humidity_rh} is outside [0, 100]")
            prev = s
        _check_close(what, sensor, lambda: sensor.read(read_timeout_s), "read()")
    finally:
        _close_quietly(sensor)


def check_pose_source(pose: PoseSource, clock: Clock, fresh_timeout_s: float = 2.0,
                      poll_s: float = 0.01) -> None:
    """Lifecycle contract of a :class:`PoseSource`: latest() refused before open, a sane :class:`Pose2D` on
    the driver clock after open, no fault(), age_s() consistent with the stamp, a newer pose within
    ``fresh_timeout_s``, close twice, latest() refused after close."""
    what = f"check_pose_source({type(pose).__name__})"
    _check_protocol(what, pose, PoseSource)
    _expect_state_error(what, pose.latest, "latest() before open()")
    t0 = clock.now()
    try:
        pose.open()
        p1 = _check_pose(what, pose.latest(), t0, clock)
        fault = pose.fault()
        if fault is not None:
            raise _fail(what, f"fault() must be None on a healthy source, got {fault!r}")
        age = pose.age_s()
        t_after = clock.now()
        if isinstance(age, bool) or not isinstance(age, (int, float)) or not math.isfinite(age) or age < 0:
            raise _fail(what, f"age_s() must be finite and >= 0 after open(), got {age!r}")
        if age > t_after - p1.stamp_s + 1e-6:
            raise _fail(what, f"age_s() {age} exceeds now - stamp_s = {t_after - p1.stamp_s}")
        deadline = clock.now() + fresh_timeout_s
        p2 = pose.latest()
        while p2.stamp_s <= p1.stamp_s and clock.now() < deadline:
            clock.sleep(poll_s)
            p2 = pose.latest()
        if not p2.stamp_s > p1.stamp_s:
            raise _fail(what, f"no newer pose within {fresh_timeout_s} s (stamp stuck at {p1.stamp_s!r}): "
                              f"a cached value or a dead source")
        _check_pose(what, p2, t0, clock)
        _check_close(what, pose, pose.latest, "latest()")
    finally:
        _close_quietly(pose)


def _check_pose(what: str, p: Pose2D, t0: float, clock: Clock) -> Pose2D:
    w = f"{what} latest()"
    _check_type(w, p, Pose2D)
    _check_finite(w, p, "stamp_s", "x_m", "y_m", "yaw_rad")
    _check_stamp(w, p.stamp_s, t0, clock)
    if not -math.pi - 1e-9 <= p.yaw_rad <= math.pi + 1e-9:
        raise _fail(w, f"yaw_rad {p.yaw_rad} is not wrapped into [-pi, pi]")
    return p
