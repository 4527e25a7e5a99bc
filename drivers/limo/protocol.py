"""AgileX Limo serial protocol: pure codecs and a byte-wise receive state machine.

Every frame is 14 bytes in both directions (hardware-protocols.md section 1.3)::

    55 0E | id_hi id_lo | d0 .. d7 | count | checksum      checksum = (d0 + .. + d7) mod 256

Multi-byte fields are big-endian and signed unless stated. Velocities are SI x1000 (int16); the encoder
ROUNDS and clamps to int16, where the vendor's C++ truncates (0.58 m/s -> 580, not 579).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import List, Optional, Tuple, Union

FRAME_HEADER = 0x55
FRAME_LENGTH = 0x0E
FRAME_SIZE = 14

ID_MOTION_COMMAND = 0x111
ID_SYSTEM_STATE = 0x211
ID_MOTION_STATE = 0x221
ID_ODOMETRY = 0x311
ID_IMU_ACCEL = 0x321
ID_IMU_GYRO = 0x322
ID_IMU_EULER = 0x323
ID_CTRL_MODE_CONFIG = 0x421

VEHICLE_NORMAL = 0
VEHICLE_ESTOP = 1
VEHICLE_EXCEPTION = 2

CONTROL_MODE_RC = 0
CONTROL_MODE_COMMAND = 1
CONTROL_MODE_UART = 2

MOTION_MODE_DIFF = 0
MOTION_MODE_ACKERMANN = 1
MOTION_MODE_MECANUM = 2
MOTION_MODE_UNKNOWN = 0xFF

INT16_MIN, INT16_MAX = -32768, 32767

# error_code bits of 0x211 (processErrorCode in the vendor drivers, mask macros in limo_message.h)
ERROR_BITS: Tuple[Tuple[int, str], ...] = (
    (0x0001, "low_battery"),
    (0x0002, "battery_warning"),
    (0x0004, "rc_lost"),
    (0x0008, "motor_1"),
    (0x0010, "motor_2"),
    (0x0020, "motor_3"),
    (0x0040, "motor_4"),
    (0x0080, "steering_encoder"),
    (0x0100, "drive_status"),
    (0x0200, "high_level_comm"),
)
ERROR_LOW_BATTERY = 0x0001
ERROR_BATTERY_WARNING = 0x0002
ERROR_RC_LOST = 0x0004
ERROR_MOTOR_1, ERROR_MOTOR_2, ERROR_MOTOR_3, ERROR_MOTOR_4 = 0x0008, 0x0010, 0x0020, 0x0040
ERROR_STEERING_ENCODER = 0x0080
ERROR_DRIVE_STATUS = 0x0100
ERROR_HIGH_LEVEL_COMM = 0x0200
# bits that make motion unsafe: the motor drivers, the drive status and the steering encoder
MOTION_BLOCKING_ERRORS = 0x0008 | 0x0010 | 0x0020 | 0x0040 | 0x0080 | 0x0100


# ------------------------------------------------------------------------------------------ frames

@dataclass(frozen=True)
class Frame:
    """One received or sent frame (header, length and checksum already checked)."""

    msg_id: int
    data: bytes        # 8 payload bytes
    count: int = 0


def checksum(data8: bytes) -> int:
    """Sum of the 8 payload bytes modulo 256 (header, length, id and count are not included)."""
    _check_payload(data8)
    return sum(bytes(data8)) & 0xFF


def encode_frame(msg_id: int, data8: bytes, count: int = 0) -> bytes:
    """``55 0E id_hi id_lo d0..d7 count checksum``."""
    _check_payload(data8)
    if not 0 <= msg_id <= 0xFFFF:
        raise ValueError(f"message id {msg_id:#x} is not 16-bit")
    if not 0 <= count <= 0xFF:
        raise ValueError(f"count {count} is not a byte")
    data8 = bytes(data8)
    head = bytes((FRAME_HEADER, FRAME_LENGTH, msg_id >> 8, msg_id & 0xFF))
    return head + data8 + bytes((count, checksum(data8)))


def decode_frame(raw: bytes) -> Frame:
    """Check and split one complete 14-byte frame; ``ValueError`` naming what is wrong otherwise."""
    raw = bytes(raw)
    if len(raw) != FRAME_SIZE:
        raise ValueError(f"frame is {len(raw)} bytes, expected {FRAME_SIZE}")
    if raw[0] != FRAME_HEADER or raw[1] != FRAME_LENGTH:
        raise ValueError(f"header {raw[0]:02X} {raw[1]:02X}, expected 55 0E")
    data = raw[4:12]
    if checksum(data) != raw[13]:
        raise ValueError(f"checksum {raw[13]:02X}, expected {checksum(data):02X}")
    return Frame((raw[2] << 8) | raw[3], data, raw[12])


def _check_payload(data8: bytes) -> None:
    if len(data8) != 8:
        raise ValueError(f"payload is {len(data8)} bytes, expected 8")


def _scaled_int16(value: float, scale: float, name: str) -> int:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return max(INT16_MIN, min(INT16_MAX, int(round(value * scale))))


# ----------------------------------------------------------------------------------- 0x111 / 0x421

@dataclass(frozen=True)
class MotionCommand:
    """0x111 host -> base: linear/lateral in m/s, angular in rad/s, steering in rad."""

    linear_mps: float
    angular_radps: float
    lateral_mps: float = 0.0
    steering_rad: float = 0.0


def encode_motion(linear_mps: float, angular_radps: float, lateral_mps: float = 0.0,
                  steering_rad: float = 0.0) -> bytes:
    """A 0x111 motion-command frame: four int16 BE of the SI value x1000, rounded and clamped to int16."""
    data = struct.pack(">hhhh",
                       _scaled_int16(linear_mps, 1000.0, "linear_mps"),
                       _scaled_int16(angular_radps, 1000.0, "angular_radps"),
                       _scaled_int16(lateral_mps, 1000.0, "lateral_mps"),
                       _scaled_int16(steering_rad, 1000.0, "steering_rad"))
    return encode_frame(ID_MOTION_COMMAND, data)


def decode_motion_command(data8: bytes) -> MotionCommand:
    _check_payload(data8)
    lin, ang, lat, steer = struct.unpack(">hhhh", bytes(data8))
    return MotionCommand(lin / 1000.0, ang / 1000.0, lat / 1000.0, steer / 1000.0)


def encode_enable_command_mode() -> bytes:
    """0x421 control-mode config with payload ``01 00 00 00 00 00 00 00`` (enter command mode)."""
    return encode_frame(ID_CTRL_MODE_CONFIG, bytes((CONTROL_MODE_COMMAND, 0, 0, 0, 0, 0, 0, 0)))


@dataclass(frozen=True)
class ControlModeConfig:
    """0x421 payload: the requested control mode (1 = command)."""

    control_mode: int


def decode_ctrl_mode_config(data8: bytes) -> ControlModeConfig:
    _check_payload(data8)
    return ControlModeConfig(data8[0])


# ------------------------------------------------------------------------------------------- 0x211

@dataclass(frozen=True)
class SystemState:
    """0x211: vehicle_state 0 normal / 1 E-stop / 2 exception; control_mode 0 RC / 1 command / 2 UART."""

    vehicle_state: int
    control_mode: int
    battery_v: float
    error_code: int
    motion_mode: int


def encode_system_state(state: SystemState) -> bytes:
    decivolts = max(0, min(0xFFFF, int(round(state.battery_v * 10.0))))
    data = struct.pack(">BBHHBB", state.vehicle_state, state.control_mode, decivolts,
                       state.error_code & 0xFFFF, state.motion_mode, 0)
    return encode_frame(ID_SYSTEM_STATE, data)


def decode_system_state(data8: bytes) -> SystemState:
    _check_payload(data8)
    vehicle, mode, decivolts, error, motion, _ = struct.unpack(">BBHHBB", bytes(data8))
    return SystemState(vehicle, mode, decivolts * 0.1, error, motion)


def decode_error_bits(error_code: int) -> Tuple[str, ...]:
    """Names of the set error bits, in bit order; unknown bits as ``"bit_0x0400"``."""
    names = [name for bit, name in ERROR_BITS if error_code & bit]
    known = 0
    for bit, _ in ERROR_BITS:
        known |= bit
    for i in range(16):
        bit = 1 << i
        if error_code & bit and not known & bit:
            names.append(f"bit_{bit:#06x}")
    return tuple(names)


# ------------------------------------------------------------------------------------------- 0x221

@dataclass(frozen=True)
class MotionState:
    """0x221 measured motion: four int16 BE / 1000. ``steering_rad`` is raw (before any calibration scale)."""

    linear_mps: float
    angular_radps: float
    lateral_mps: float
    steering_rad: float


def encode_motion_state(state: MotionState) -> bytes:
    data = struct.pack(">hhhh",
                       _scaled_int16(state.linear_mps, 1000.0, "linear_mps"),
                       _scaled_int16(state.angular_radps, 1000.0, "angular_radps"),
                       _scaled_int16(state.lateral_mps, 1000.0, "lateral_mps"),
                       _scaled_int16(state.steering_rad, 1000.0, "steering_rad"))
    return encode_frame(ID_MOTION_STATE, data)


def decode_motion_state(data8: bytes) -> MotionState:
    _check_payload(data8)
    lin, ang, lat, steer = struct.unpack(">hhhh", bytes(data8))
    return MotionState(lin / 1000.0, ang / 1000.0, lat / 1000.0, steer / 1000.0)


# ------------------------------------------------------------------------------------------- 0x311

@dataclass(frozen=True)
class Odometry:
    """0x311 wheel odometry: accumulated travel per side, two int32 BE (unit assumed mm, UNVERIFIED)."""

    left_mm: int
    right_mm: int


def _wrap_int32(v: int) -> int:
    return (int(v) + 2 ** 31) % 2 ** 32 - 2 ** 31


def encode_odometry(odom: Odometry) -> bytes:
    """Counters wrap modulo 2**32 like an int32 accumulator."""
    data = struct.pack(">ii", _wrap_int32(odom.left_mm), _wrap_int32(odom.right_mm))
    return encode_frame(ID_ODOMETRY, data)


def decode_odometry(data8: bytes) -> Odometry:
    _check_payload(data8)
    left, right = struct.unpack(">ii", bytes(data8))
    return Odometry(left, right)


# ------------------------------------------------------------------------------------- 0x321-0x323

@dataclass(frozen=True)
class ImuAccel:
    """0x321: three int16 BE / 100 (unit assumed m/s^2, UNVERIFIED)."""

    x_mps2: float
    y_mps2: float
    z_mps2: float


@dataclass(frozen=True)
class ImuGyro:
    """0x322: three int16 BE / 100 in deg/s (the vendor driver converts to rad/s)."""

    x_degps: float
    y_degps: float
    z_degps: float


@dataclass(frozen=True)
class ImuEuler:
    """0x323: three int16 BE / 100 in degrees, in the order yaw, pitch, roll."""

    yaw_deg: float
    pitch_deg: float
    roll_deg: float


def _encode_triple(msg_id: int, a: float, b: float, c: float) -> bytes:
    data = struct.pack(">hhhxx", _scaled_int16(a, 100.0, "a"), _scaled_int16(b, 100.0, "b"),
                       _scaled_int16(c, 100.0, "c"))
    return encode_frame(msg_id, data)


def _decode_triple(data8: bytes) -> Tuple[float, float, float]:
    _check_payload(data8)
    a, b, c = struct.unpack(">hhh", bytes(data8[:6]))
    return a / 100.0, b / 100.0, c / 100.0


def encode_imu_accel(m: ImuAccel) -> bytes:
    return _encode_triple(ID_IMU_ACCEL, m.x_mps2, m.y_mps2, m.z_mps2)


def encode_imu_gyro(m: ImuGyro) -> bytes:
    return _encode_triple(ID_IMU_GYRO, m.x_degps, m.y_degps, m.z_degps)


def encode_imu_euler(m: ImuEuler) -> bytes:
    return _encode_triple(ID_IMU_EULER, m.yaw_deg, m.pitch_deg, m.roll_deg)


def decode_imu_accel(data8: bytes) -> ImuAccel:
    return ImuAccel(*_decode_triple(data8))


def decode_imu_gyro(data8: bytes) -> ImuGyro:
    return ImuGyro(*_decode_triple(data8))


def decode_imu_euler(data8: bytes) -> ImuEuler:
    return ImuEuler(*_decode_triple(data8))


# ---------------------------------------------------------------------------------------- dispatch

Message = Union[MotionCommand, ControlModeConfig, SystemState, MotionState, Odometry, ImuAccel, ImuGyro,
                ImuEuler]

_DECODERS = {
    ID_MOTION_COMMAND: decode_motion_command,
    ID_CTRL_MODE_CONFIG: decode_ctrl_mode_config,
    ID_SYSTEM_STATE: decode_system_state,
    ID_MOTION_STATE: decode_motion_state,
    ID_ODOMETRY: decode_odometry,
    ID_IMU_ACCEL: decode_imu_accel,
    ID_IMU_GYRO: decode_imu_gyro,
    ID_IMU_EULER: decode_imu_euler,
}


def decode_message(frame: Frame) -> Optional[Message]:
    """The typed payload of a frame, or ``None`` for an id not parsed here (e.g. 0x251 actuators)."""
    decoder = _DECODERS.get(frame.msg_id)
    return decoder(frame.data) if decoder is not None else None


# ---------------------------------------------------------------------------------------- receiver

_WAIT_HEADER, _WAIT_LENGTH, _WAIT_ID_HIGH, _WAIT_ID_LOW, _WAIT_DATA, _WAIT_COUNT, _WAIT_CHECK = range(7)


class FrameParser:
    """Byte-wise receive state machine, resynchronising exactly like the vendor C++ (``processRxData``):

    wait for 0x55 -> require 0x0E (any other byte, 0x55 included, restarts the wait) -> id high -> id low
    -> 8 data bytes -> count -> checksum. A bad checksum drops the frame and restarts the wait; nothing is
    re-scanned.

    Counters: ``frames_ok``, ``checksum_errors``, ``garbage_bytes`` (bytes dropped outside a frame, including
    a 0x55 whose next byte is not 0x0E). ``last_bad_frame`` holds the raw bytes of the latest bad frame.
    """

    def __init__(self) -> None:
        self.frames_ok = 0
        self.checksum_errors = 0
        self.garbage_bytes = 0
        self.last_bad_frame: Optional[bytes] = None
        self._state = _WAIT_HEADER
        self._buf = bytearray()

    def feed(self, data: bytes) -> List[Frame]:
        """Consume bytes; return the frames completed by them, in order."""
        out: List[Frame] = []
        for b in bytes(data):
            st = self._state
            if st == _WAIT_HEADER:
                if b == FRAME_HEADER:
                    self._buf = bytearray((b,))
                    self._state = _WAIT_LENGTH
                else:
                    self.garbage_bytes += 1
            elif st == _WAIT_LENGTH:
                if b == FRAME_LENGTH:
                    self._buf.append(b)
                    self._state = _WAIT_ID_HIGH
                else:
                    self.garbage_bytes += 2
                    self._state = _WAIT_HEADER
            elif st == _WAIT_ID_HIGH:
                self._buf.append(b)
                self._state = _WAIT_ID_LOW
            elif st == _WAIT_ID_LOW:
                self._buf.append(b)
                self._state = _WAIT_DATA
            elif st == _WAIT_DATA:
                self._buf.append(b)
                if len(self._buf) == 12:
                    self._state = _WAIT_COUNT
            elif st == _WAIT_COUNT:
                self._buf.append(b)
                self._state = _WAIT_CHECK
            else:  # _WAIT_CHECK
                self._buf.append(b)
                self._state = _WAIT_HEADER
                raw = bytes(self._buf)
                data8 = raw[4:12]
                if checksum(data8) == b:
                    self.frames_ok += 1
                    out.append(Frame((raw[2] << 8) | raw[3], data8, raw[12]))
                else:
                    self.checksum_errors += 1
                    self.last_bad_frame = raw
        return out
