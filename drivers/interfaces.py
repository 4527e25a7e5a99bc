"""One ``typing.Protocol`` per role, returning frozen dataclasses with units in the field names and a monotonic
timestamp (``stamp_s``, seconds on the driver's clock) so staleness can be judged.

Lifecycle (ros2_control style): construction does no I/O; ``open()`` connects and verifies the device within a
timeout; motion is refused before ``arm()`` (:class:`drivers.errors.DriverStateError`); ``close()`` stops first and
is idempotent. Every driver is a context manager (``with drv: ...`` opens and closes).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional, Protocol, Tuple, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    """An injectable monotonic clock (seconds). Every wait goes through ``sleep`` so a simulated clock can run a
    whole mission in simulated time; real drivers use :class:`MonotonicClock`."""

    def now(self) -> float: ...
    def sleep(self, dt_s: float) -> None: ...


class MonotonicClock:
    """Wall time: :func:`time.monotonic` and :func:`time.sleep`."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt_s: float) -> None:
        if dt_s > 0:
            time.sleep(dt_s)


@dataclass(frozen=True)
class BaseStatus:
    """What the base reports about itself."""

    stamp_s: float
    armed: bool
    estop: bool
    battery_v: float
    error_bits: int
    faults: Tuple[str, ...]          # decoded error bits, e.g. ("low_battery", "motor_1")
    linear_mps: float                # measured linear velocity
    angular_radps: float             # measured angular velocity
    moving: bool


@dataclass(frozen=True)
class MoveResult:
    """Outcome of a fixed-step move (eq. 14): turn to a heading, then travel a distance."""

    ok: bool
    reason: str                      # "arrived", "timeout", "pose_stale", "no_progress", "estop", "fault"
    start_xy_m: Tuple[float, float]
    end_xy_m: Tuple[float, float]
    travelled_m: float
    duration_s: float


@dataclass(frozen=True)
class GasSample:
    """One gas-sensor reading."""

    stamp_s: float
    co2_ppm: float
    temperature_c: float
    humidity_rh: float


@dataclass(frozen=True)
class Pose2D:
    """Robot pose in the search-area frame."""

    stamp_s: float
    x_m: float
    y_m: float
    yaw_rad: float


@runtime_checkable
class RobotBase(Protocol):
    """A mobile base driven by velocity commands. Fixed-step moves (eq. 14) are closed-loop on a pose source in
    :func:`drivers.motion.move_step`, which works for any base."""

    def open(self) -> None: ...
    def arm(self) -> None: ...
    def disarm(self) -> None: ...
    def command_velocity(self, linear_mps: float, angular_radps: float) -> None: ...
    def stop(self) -> None: ...
    def status(self) -> BaseStatus: ...
    def close(self) -> None: ...


@runtime_checkable
class GasSensor(Protocol):
    """A gas sensor: ``read(timeout_s)`` returns the newest sample taken after the call started waiting, or raises
    :class:`drivers.errors.DeviceTimeoutError` / :class:`drivers.errors.InvalidReadingError`."""

    def open(self) -> None: ...
    def read(self, timeout_s: float) -> GasSample: ...
    def close(self) -> None: ...


@runtime_checkable
class PoseSource(Protocol):
    """A pose source: ``latest()`` is the newest pose (raises :class:`drivers.errors.DeviceTimeoutError` if none
    has arrived yet); ``age_s()`` is how old it is on the source's clock (``inf`` if none); ``fault()`` is
    ``None`` while the source trusts its input, else a sticky text starting with the fault's name (the Zenoh
    source: ``"pose_publisher_conflict: ..."`` once a second publisher appears on its key). The mission raises a
    failsafe on a fault and never uses the pose for motion while one is set."""

    def open(self) -> None: ...
    def latest(self) -> Pose2D: ...
    def age_s(self) -> float: ...
    def fault(self) -> Optional[str]: ...
    def close(self) -> None: ...
