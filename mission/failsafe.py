"""Failsafes: conditions ranked by severity (NONE < WARN < HOLD < STOP < ESTOP) and an arbiter where the highest
wins. Time is an argument; the arbiter keeps only the hysteresis state.

Each condition maps its inputs to a raw severity every update. Hysteresis: a raw level at or above the latched
one is latched at once (the thresholds themselves are the confirmation: an age in seconds, N consecutive
errors); a lower raw level is latched only after it has held for ``clear_s`` without interruption. ESTOP is
final: once latched the arbiter answers ESTOP forever. A HOLD that lasts longer than ``hold_timeout_s`` becomes a
STOP (``hold_timeout``).

Conditions (docs/mission.md, "Failsafes"): ``estop`` (base E-stop: ESTOP), ``base_fault`` (base error bits, by
:data:`FAULT_SEVERITY`), ``base_timeout`` (no base status for ``base_timeout_s``: HOLD), ``pose_stale`` (pose
older than ``pose_max_age_s``: HOLD; than ``pose_lost_s``: STOP), ``pose_jump`` (a displacement the robot's top
speed cannot explain by more than ``pose_jump_m``: HOLD), ``outside_area`` (pose more than
``outside_tolerance_m`` outside the area: STOP), ``sensor_errors`` (N consecutive failed reads: WARN / HOLD /
STOP at the three thresholds), ``session_lost`` (the Zenoh session or the pose publisher's liveliness token
gone: HOLD), ``step_limit`` (more moves than the limit: STOP), ``no_safe_heading`` (every heading leaves the
area: STOP), ``operator_pause`` (remote pause: HOLD).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np


class Severity(IntEnum):
    NONE = 0
    WARN = 1
    HOLD = 2
    STOP = 3
    ESTOP = 4


# Limo error bits (BaseStatus.faults names) -> severity. Unknown names ("bit_12") are WARN.
FAULT_SEVERITY: Dict[str, Severity] = {
    "battery_warning": Severity.WARN,
    "rc_lost": Severity.WARN,
    "high_level_comm": Severity.HOLD,
    "low_battery": Severity.STOP,
    "motor_1": Severity.STOP, "motor_2": Severity.STOP, "motor_3": Severity.STOP, "motor_4": Severity.STOP,
    "drive_status": Severity.STOP,
    "steering_encoder": Severity.STOP,
    "vehicle_exception": Severity.STOP,
}

CONDITIONS = ("estop", "base_fault", "base_timeout", "pose_stale", "pose_jump", "outside_area", "sensor_errors",
              "session_lost", "step_limit", "no_safe_heading", "operator_pause", "hold_timeout")


@dataclass(frozen=True)
class Thresholds:
    """The numbers the conditions use (from :class:`mission.config.FailsafeConfig` and the env config)."""

    area_m: Tuple[float, float] = (8.0, 8.0)
    max_steps: int = 150
    pose_max_age_s: float = 1.0
    pose_lost_s: float = 10.0
    pose_jump_m: float = 0.5
    max_speed_mps: float = 1.5
    sensor_errors_warn: int = 1
    sensor_errors_hold: int = 3
    sensor_errors_stop: int = 10
    base_timeout_s: float = 1.0
    outside_tolerance_m: float = 0.5
    clear_s: float = 1.0
    hold_timeout_s: float = 120.0

    @classmethod
    def from_config(cls, fs, area_m: Sequence[float], max_steps: int) -> Thresholds:
        """Every threshold of the same name from ``fs`` (a :class:`mission.config.FailsafeConfig`)."""
        same = {f.name: getattr(fs, f.name) for f in dataclasses.fields(cls) if hasattr(fs, f.name)}
        return cls(area_m=(float(area_m[0]), float(area_m[1])), max_steps=int(max_steps), **same)


@dataclass(frozen=True)
class FailsafeInputs:
    """One observation of everything the conditions watch."""

    pose_age_s: float = 0.0
    pose_xy_m: Optional[Tuple[float, float]] = None
    sensor_errors: int = 0                     # consecutive failed reads
    base_status_age_s: float = 0.0             # inf when status() failed
    base_estop: bool = False
    base_faults: Tuple[str, ...] = ()
    session_alive: bool = True
    steps: int = 0
    no_safe_heading: bool = False
    operator_pause: bool = False


@dataclass(frozen=True)
class FailsafeEvent:
    """A condition's latched severity changed."""

    t_s: float
    name: str
    severity: Severity
    previous: Severity
    detail: str


@dataclass(frozen=True)
class Verdict:
    severity: Severity
    reasons: Tuple[str, ...]            # the conditions at ``severity`` (empty for NONE)
    events: Tuple[FailsafeEvent, ...]   # changes in this update

    @property
    def text(self) -> str:
        return ",".join(self.reasons)


class _Latch:
    """Hysteresis of one condition."""

    def __init__(self) -> None:
        self.level = Severity.NONE
        self.detail = ""
        self.lower_since: Optional[float] = None

    def update(self, now: float, raw: Severity, detail: str, clear_s: float) -> bool:
        """Feed a raw level; True if the latched level changed."""
        if raw >= self.level:
            changed = raw != self.level
            self.level, self.lower_since = raw, None
            if raw > Severity.NONE:
                self.detail = detail
            return changed
        if self.lower_since is None:
            self.lower_since = now
        if now - self.lower_since >= clear_s - 1e-9:
            self.level, self.lower_since, self.detail = raw, None, detail
            return True
        return False


def _outside_by(xy: Tuple[float, float], area_m: Tuple[float, float]) -> float:
    dx = max(0.0 - xy[0], xy[0] - area_m[0], 0.0)
    dy = max(0.0 - xy[1], xy[1] - area_m[1], 0.0)
    return math.hypot(dx, dy)


class FailsafeArbiter:
    """Evaluates every condition, latches with hysteresis, and answers the highest severity."""

    def __init__(self, th: Thresholds):
        self.th = th
        self.latches: Dict[str, _Latch] = {n: _Latch() for n in CONDITIONS}
        self._last_pose: Optional[Tuple[float, float, float]] = None   # t, x, y
        self._hold_since: Optional[float] = None
        self._estop = False
        self.severity = Severity.NONE

    def _raw(self, now: float, i: FailsafeInputs) -> Dict[str, Tuple[Severity, str]]:
        th = self.th
        r: Dict[str, Tuple[Severity, str]] = {}
        r["estop"] = (Severity.ESTOP, "base reports E-stop") if i.base_estop else (Severity.NONE, "")
        if i.base_faults:
            sev = max(FAULT_SEVERITY.get(f, Severity.WARN) for f in i.base_faults)
            r["base_fault"] = (sev, "base error bits: " + ", ".join(i.base_faults))
        else:
            r["base_fault"] = (Severity.NONE, "")
        r["base_timeout"] = ((Severity.HOLD, f"no base status for {i.base_status_age_s:.2f} s "
                              f"(limit {th.base_timeout_s} s)") if not i.base_status_age_s <= th.base_timeout_s
                             else (Severity.NONE, ""))
        age = i.pose_age_s
        if not age <= th.pose_lost_s:
            r["pose_stale"] = (Severity.STOP, f"pose {age:.2f} s old (lost after {th.pose_lost_s} s)")
        elif age > th.pose_max_age_s:
            r["pose_stale"] = (Severity.HOLD, f"pose {age:.2f} s old (limit {th.pose_max_age_s} s)")
        else:
            r["pose_stale"] = (Severity.NONE, "")
        r["pose_jump"] = (Severity.NONE, "")
        r["outside_area"] = (Severity.NONE, "")
        if i.pose_xy_m is not None:
            x, y = i.pose_xy_m
            if self._last_pose is not None:
                t0, x0, y0 = self._last_pose
                moved = math.hypot(x - x0, y - y0)
                allowed = th.max_speed_mps * max(0.0, now - t0)
                if moved - allowed > th.pose_jump_m:
                    r["pose_jump"] = (Severity.HOLD, f"pose jumped {moved:.2f} m in {now - t0:.2f} s "
                                      f"(at most {allowed:.2f} m + {th.pose_jump_m} m)")
            self._last_pose = (now, x, y)
            out = _outside_by((x, y), th.area_m)
            if out > th.outside_tolerance_m:
                r["outside_area"] = (Severity.STOP, f"pose ({x:.2f}, {y:.2f}) is {out:.2f} m outside the area")
        n = i.sensor_errors
        if n >= th.sensor_errors_stop:
            r["sensor_errors"] = (Severity.STOP, f"{n} consecutive sensor errors")
        elif n >= th.sensor_errors_hold:
            r["sensor_errors"] = (Severity.HOLD, f"{n} consecutive sensor errors")
        elif n >= th.sensor_errors_warn:
            r["sensor_errors"] = (Severity.WARN, f"{n} consecutive sensor error(s)")
        else:
            r["sensor_errors"] = (Severity.NONE, "")
        r["session_lost"] = (Severity.NONE, "") if i.session_alive else (Severity.HOLD, "zenoh session or pose "
                                                                           "publisher lost")
        r["step_limit"] = ((Severity.STOP, f"{i.steps} moves, limit {th.max_steps}") if i.steps > th.max_steps
                           else (Severity.NONE, ""))
        r["no_safe_heading"] = ((Severity.STOP, "every heading leaves the area") if i.no_safe_heading
                                else (Severity.NONE, ""))
        r["operator_pause"] = (Severity.HOLD, "operator pause") if i.operator_pause else (Severity.NONE, "")
        return r

    def update(self, now: float, inputs: FailsafeInputs) -> Verdict:
        events: List[FailsafeEvent] = []
        raw = self._raw(now, inputs)
        for name, (sev, detail) in raw.items():
            latch = self.latches[name]
            prev = latch.level
            if latch.update(now, sev, detail, self.th.clear_s):
                events.append(FailsafeEvent(now, name, latch.level, prev, latch.detail if latch.level else detail))
        level = max(lt.level for n, lt in self.latches.items() if n != "hold_timeout")
        # a HOLD that does not clear in time becomes a STOP
        if level == Severity.HOLD:
            if self._hold_since is None:
                self._hold_since = now
        else:
            self._hold_since = None
        ht = self.latches["hold_timeout"]
        timed_out = self._hold_since is not None and now - self._hold_since > self.th.hold_timeout_s
        if timed_out and ht.level < Severity.STOP:
            events.append(FailsafeEvent(now, "hold_timeout", Severity.STOP, ht.level,
                                        f"HOLD for more than {self.th.hold_timeout_s} s"))
            ht.level, ht.detail = Severity.STOP, f"HOLD for more than {self.th.hold_timeout_s} s"
        level = max(level, ht.level)
        if level == Severity.ESTOP:
            self._estop = True
        if self._estop:
            level = Severity.ESTOP
            self.latches["estop"].level = Severity.ESTOP      # final: never clears
        self.severity = level
        reasons = tuple(n for n, lt in self.latches.items() if lt.level == level and level > Severity.NONE)
        return Verdict(level, reasons, tuple(events))

    def active(self) -> Dict[str, Tuple[Severity, str]]:
        """Conditions latched above NONE, with their detail."""
        return {n: (lt.level, lt.detail) for n, lt in self.latches.items() if lt.level > Severity.NONE}


def safe_heading(position_xy: Sequence[float], heading_rad: float, step_m: float, area_m: Sequence[float],
                 margin_m: float = 0.0, resolution_deg: float = 1.0) -> Optional[float]:
    """The heading nearest to ``heading_rad`` whose step stays inside the area shrunk by ``margin_m``
    (ties: counter-clockwise first); ``heading_rad`` itself if it stays inside; ``None`` if none does."""
    n = int(round(180.0 / resolution_deg))
    k = np.arange(n + 1)
    offs = np.stack([k, -k], axis=1).ravel()[1:] * math.radians(resolution_deg)   # 0, +d, -d, +2d, -2d, ...
    cand = heading_rad + offs
    x = position_xy[0] + step_m * np.cos(cand)
    y = position_xy[1] + step_m * np.sin(cand)
    lo, hx, hy = margin_m - 1e-9, area_m[0] - margin_m + 1e-9, area_m[1] - margin_m + 1e-9
    ok = (x >= lo) & (x <= hx) & (y >= lo) & (y <= hy)
    if not ok.any():
        return None
    j = int(np.argmax(ok))
    return float(heading_rad) if j == 0 else float(math.atan2(math.sin(cand[j]), math.cos(cand[j])))


def render_fault_table() -> str:
    """The base error bits and their severity, as a markdown table (docs/mission.md)."""
    lines = ["| base error bit | severity |", "|---|---|"]
    lines += [f"| `{name}` | {sev.name} |" for name, sev in FAULT_SEVERITY.items()]
    lines.append("| any other (`bit_<n>`) | WARN |")
    return "\n".join(lines) + "\n"
