"""An AgileX Limo base on the slave side of a pty, speaking the real 14-byte serial protocol.

The emulator thread (``fieldste-limo-emu``) parses host frames with the driver's own :class:`FrameParser`,
enters command mode on 0x421, takes 0x111 velocity commands (ignored outside command mode, under E-stop or a
motor fault), integrates a differential-drive model with acceleration limits into the shared
:class:`RobotState`, and emits 0x211, 0x221, 0x311 (wheel travel in mm), 0x321, 0x322 and 0x323 at
``rate_hz``. A command watchdog zeroes the command when no 0x111 arrives for ``watchdog_s``.
:class:`LimoFaults` may be changed while it runs.
"""

from __future__ import annotations

import collections
import errno
import fcntl
import math
import os
import threading
from dataclasses import dataclass
from typing import Deque, List, Optional, Tuple

from drivers.interfaces import Clock, MonotonicClock
from drivers.limo import protocol as p
from sim.ptylink import PtyLink
from sim.world import RobotState

TRACK_M = 0.172            # Limo track width (hardware-protocols.md 1.5)
GRAVITY_MPS2 = 9.81


@dataclass
class LimoFaults:
    """Fault knobs, read by the emulator thread on every tick (assign fields while it runs)."""

    drop_outgoing: bool = False              # send nothing at all (a mute base)
    drop_ids: Tuple[int, ...] = ()           # never send these frame ids (e.g. (0x211,))
    ignore_enable: bool = False              # 0x421 does not enter command mode
    corrupt_checksum: bool = False           # every outgoing frame carries a wrong checksum
    corrupt_every_n: int = 0                 # every n-th outgoing frame carries a wrong checksum (0: off)
    garbage: bytes = b""                     # bytes written before the frames of a tick ...
    garbage_every_n: int = 1                 # ... of every n-th tick
    delay_s: float = 0.0                     # latency added to every outgoing byte
    estop: bool = False                      # vehicle_state=1; motion refused and braked
    error_bits: int = 0                      # OR'ed into error_code (protocol.ERROR_*); motor bits: no motion
    battery_v: float = 12.3
    disconnect: bool = False                 # close the pty (permanent for this emulator)


class LimoEmulator:
    """Emulated Limo: ``start()`` returns the pty path the driver opens; ``stop()`` joins the thread."""

    def __init__(self, state: RobotState, rate_hz: float = 50.0, clock: Optional[Clock] = None,
                 faults: Optional[LimoFaults] = None, watchdog_s: float = 0.5,
                 max_linear_accel_mps2: float = 1.5, max_angular_accel_radps2: float = 6.0,
                 max_linear_mps: float = 1.0, max_angular_radps: float = 3.0):
        self.state = state
        self.rate_hz = float(rate_hz)
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.faults = faults if faults is not None else LimoFaults()
        self.watchdog_s = float(watchdog_s)
        self.max_linear_accel_mps2 = float(max_linear_accel_mps2)
        self.max_angular_accel_radps2 = float(max_angular_accel_radps2)
        self.max_linear_mps = float(max_linear_mps)
        self.max_angular_radps = float(max_angular_radps)

        self._lock = threading.Lock()
        self._stop_evt = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._link: Optional[PtyLink] = None
        self._parser = p.FrameParser()
        self._received: Deque[Tuple[float, p.Frame]] = collections.deque(maxlen=20000)
        self._pending: Deque[Tuple[float, bytes]] = collections.deque()
        self.control_mode = p.CONTROL_MODE_RC
        self.last_command: Optional[p.MotionCommand] = None
        self._cmd = (0.0, 0.0)
        self._last_cmd_t = -math.inf
        self.linear_mps = 0.0
        self.angular_radps = 0.0
        self._accel_x = 0.0
        self._left_mm = 0.0
        self._right_mm = 0.0
        self._sent = 0
        self._ticks = 0
        self.frames_dropped = 0
        self.disconnected = False

    # ----------------------------------------------------------------------------------- lifecycle

    def start(self) -> str:
        if self._thread is not None:
            raise RuntimeError("emulator already started")
        self._link = PtyLink()
        flags = fcntl.fcntl(self._link.master_fd, fcntl.F_GETFL)
        fcntl.fcntl(self._link.master_fd, fcntl.F_SETFL, flags | os.O_NONBLOCK)
        self._stop_evt.clear()
        self._thread = threading.Thread(target=self._run, name="fieldste-limo-emu", daemon=True)
        self._thread.start()
        return self._link.port

    @property
    def port(self) -> str:
        if self._link is None:
            raise RuntimeError("emulator not started")
        return self._link.port

    def stop(self) -> None:
        self._stop_evt.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._link is not None:
            self._link.close()

    def __enter__(self) -> LimoEmulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------------------------- inspection

    def received(self, msg_id: Optional[int] = None,
                 since_s: float = -math.inf) -> List[Tuple[float, p.Frame]]:
        """Frames received from the host (with their time on the emulator clock), optionally filtered."""
        with self._lock:
            return [(t, f) for t, f in self._received
                    if t >= since_s and (msg_id is None or f.msg_id == msg_id)]

    @property
    def checksum_errors(self) -> int:
        with self._lock:
            return self._parser.checksum_errors

    # -------------------------------------------------------------------------------------- thread

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        last_tick = self.clock.now()
        next_tick = last_tick
        link = self._link
        assert link is not None
        while not self._stop_evt.is_set():
            if self.faults.disconnect and not self.disconnected:
                link.close()
                self.disconnected = True
            if self.disconnected:
                self._stop_evt.wait(0.02)
                continue
            now = self.clock.now()
            wait = max(0.0, min(next_tick - now, 0.02))
            if self._pending:
                wait = max(0.0, min(wait, self._pending[0][0] - now))
            data = link.read(4096, timeout_s=wait)
            now = self.clock.now()
            if data:
                with self._lock:
                    frames = self._parser.feed(data)
                for frame in frames:
                    self._on_frame(now, frame)
            if now >= next_tick:
                self._tick(now, now - last_tick)
                last_tick = now
                next_tick += period
                if next_tick < now:
                    next_tick = now + period
            self._flush(now)

    def _on_frame(self, now: float, frame: p.Frame) -> None:
        with self._lock:
            self._received.append((now, frame))
        msg = p.decode_message(frame)
        if isinstance(msg, p.ControlModeConfig):
            known = (p.CONTROL_MODE_RC, p.CONTROL_MODE_COMMAND)
            if not self.faults.ignore_enable and msg.control_mode in known:
                self.control_mode = msg.control_mode
        elif isinstance(msg, p.MotionCommand):
            self.last_command = msg
            if self.control_mode == p.CONTROL_MODE_COMMAND and not self._motion_refused():
                lin = max(-self.max_linear_mps, min(self.max_linear_mps, msg.linear_mps))
                ang = max(-self.max_angular_radps, min(self.max_angular_radps, msg.angular_radps))
                self._cmd = (lin, ang)
                self._last_cmd_t = now

    def _motion_refused(self) -> bool:
        return self.faults.estop or bool(self.faults.error_bits & p.MOTION_BLOCKING_ERRORS)

    def _tick(self, now: float, dt: float) -> None:
        dt = max(0.0, min(dt, 0.2))
        if now - self._last_cmd_t > self.watchdog_s or self._motion_refused():
            self._cmd = (0.0, 0.0)
        if self.faults.estop:
            self.linear_mps = self.angular_radps = 0.0          # E-stop brakes at once
        prev_v = self.linear_mps
        self.linear_mps = _approach(self.linear_mps, self._cmd[0], self.max_linear_accel_mps2 * dt)
        self.angular_radps = _approach(self.angular_radps, self._cmd[1], self.max_angular_accel_radps2 * dt)
        v, w = self.linear_mps, self.angular_radps
        x, y, yaw = self.state.get()
        mid = yaw + 0.5 * w * dt
        self.state.set(x + v * math.cos(mid) * dt, y + v * math.sin(mid) * dt, yaw + w * dt)
        self._left_mm += (v - 0.5 * w * TRACK_M) * dt * 1000.0
        self._right_mm += (v + 0.5 * w * TRACK_M) * dt * 1000.0
        self._accel_x = (v - prev_v) / dt if dt > 0 else 0.0
        self._emit(now, self._frames(self.state.get()[2]))

    def _frames(self, yaw_rad: float) -> List[bytes]:
        f = self.faults
        vehicle = p.VEHICLE_ESTOP if f.estop else p.VEHICLE_NORMAL
        sys_state = p.SystemState(vehicle, self.control_mode, f.battery_v, f.error_bits & 0xFFFF,
                                  p.MOTION_MODE_DIFF)
        v, w = self.linear_mps, self.angular_radps
        return [
            p.encode_system_state(sys_state),
            p.encode_motion_state(p.MotionState(v, w, 0.0, 0.0)),
            p.encode_odometry(p.Odometry(int(round(self._left_mm)), int(round(self._right_mm)))),
            p.encode_imu_accel(p.ImuAccel(self._accel_x, v * w, GRAVITY_MPS2)),
            p.encode_imu_gyro(p.ImuGyro(0.0, 0.0, math.degrees(w))),
            p.encode_imu_euler(p.ImuEuler(math.degrees(yaw_rad), 0.0, 0.0)),
        ]

    def _emit(self, now: float, frames: List[bytes]) -> None:
        f = self.faults
        if f.drop_outgoing:
            self.frames_dropped += len(frames)
            return
        self._ticks += 1
        out = bytearray(f.garbage if f.garbage_every_n > 0 and self._ticks % f.garbage_every_n == 0 else b"")
        for raw in frames:
            if (raw[2] << 8 | raw[3]) in f.drop_ids:
                self.frames_dropped += 1
                continue
            self._sent += 1
            if f.corrupt_checksum or (f.corrupt_every_n > 0 and self._sent % f.corrupt_every_n == 0):
                raw = raw[:-1] + bytes(((raw[-1] + 0x5A) & 0xFF,))
            out += raw
        if out:
            self._pending.append((now + max(0.0, f.delay_s), bytes(out)))

    def _flush(self, now: float) -> None:
        link = self._link
        while self._pending and self._pending[0][0] <= now and link is not None:
            _, data = self._pending.popleft()
            try:
                os.write(link.master_fd, data)   # non-blocking: with no reader, bytes are lost as on a UART
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EIO):
                    raise


def _approach(value: float, target: float, max_step: float) -> float:
    return value + max(-max_step, min(max_step, target - value))
