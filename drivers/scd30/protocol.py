"""Sensirion SCD30 over Modbus RTU: pure codecs (hardware-protocols.md section 2.3).

Link: 19200 baud, 8N1, slave address 0x61. Every request is 8 bytes::

    addr | fc | reg_hi reg_lo | value_hi value_lo (or count) | crc_lo crc_hi

FC 0x03 reads holding registers; the reply is ``addr fc nbytes data.. crc_lo crc_hi``. FC 0x06 writes one
register; the reply is a byte-identical echo of the request. An error reply is ``addr fc|0x80 code crc_lo
crc_hi``. The CRC is CRC-16/Modbus (init 0xFFFF, reflected polynomial 0xA001) over every byte before it, sent
low byte first.

Measurements are three big-endian IEEE-754 binary32 floats (CO2 ppm, temperature C, RH %), the most
significant register of each float first.

Both sides live here: the master's encoders/decoders (used by :mod:`drivers.scd30.driver`) and the slave's
(used by the emulator), so one set of codecs is tested against the vendor's golden frames.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

from drivers.errors import ChecksumError, DeviceReportedError, FrameError, InvalidReadingError, hexbytes

SLAVE_ADDRESS = 0x61
BAUDRATE = 19200

FC_READ_HOLDING = 0x03
FC_READ_INPUT = 0x04          # listed as available by Sensirion; the emulator answers it like 0x03
FC_WRITE_SINGLE = 0x06
EXCEPTION_FLAG = 0x80

# Register map (hardware-protocols.md 2.3, addresses from the Linux scd30_serial.c)
REG_FIRMWARE_VERSION = 0x0020        # read, 1 register: major << 8 | minor
REG_MEASUREMENT_INTERVAL = 0x0025    # read/write, seconds
REG_DATA_READY = 0x0027              # read, 1 register: 1 ready / 0 not
REG_READ_MEASUREMENT = 0x0028        # read, 6 registers (0x0028..0x002D)
REG_SOFT_RESET = 0x0034              # write 0x0001
REG_START_CONTINUOUS = 0x0036        # write ambient pressure mbar, or 0
REG_STOP_CONTINUOUS = 0x0037         # write 0x0001
REG_ALTITUDE = 0x0038                # read/write, metres above sea level
REG_FORCED_RECALIBRATION = 0x0039    # read/write, reference ppm
REG_ASC = 0x003A                     # read/write, 1 on / 0 off
REG_TEMPERATURE_OFFSET = 0x003B      # read/write, units of 0.01 C

MEASUREMENT_REGISTERS = 6
MEASUREMENT_BYTES = 12

INTERVAL_MIN_S, INTERVAL_MAX_S = 2, 1800
PRESSURE_MIN_MBAR, PRESSURE_MAX_MBAR = 700, 1400      # or 0: no pressure compensation
FRC_MIN_PPM, FRC_MAX_PPM = 400, 2000

# Physical range of a valid reading (datasheet: CO2 0-40000 ppm; T and RH from the sensor's ratings)
CO2_RANGE_PPM = (0.0, 40000.0)
TEMPERATURE_RANGE_C = (-40.0, 70.0)
HUMIDITY_RANGE_RH = (0.0, 100.0)

REQUEST_LENGTH = 8
WRITE_RESPONSE_LENGTH = 8
EXCEPTION_RESPONSE_LENGTH = 5

EXCEPTION_MEANINGS: Dict[int, str] = {
    0x01: "illegal function",
    0x02: "illegal data address",
    0x03: "illegal data value",
    0x04: "slave device failure",
    0x05: "acknowledge",
    0x06: "slave device busy",
    0x08: "memory parity error",
    0x0A: "gateway path unavailable",
    0x0B: "gateway target device failed to respond",
}
EXC_ILLEGAL_FUNCTION = 0x01
EXC_ILLEGAL_DATA_ADDRESS = 0x02
EXC_ILLEGAL_DATA_VALUE = 0x03


class ModbusExceptionError(DeviceReportedError):
    """The sensor answered with a Modbus exception response (``fc | 0x80``, code)."""

    def __init__(self, message: str, *, function_code: int, code: int, port: Optional[str] = None,
                 data: Optional[bytes] = None):
        self.function_code = function_code
        self.code = code
        super().__init__(message, port=port, data=data)


# --------------------------------------------------------------------------------------------------- CRC

def _make_crc_table() -> Tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _make_crc_table()


def crc16_modbus(data: bytes) -> int:
    """CRC-16/Modbus: init 0xFFFF, reflected polynomial 0xA001, no final XOR. ``b'123456789'`` -> 0x4B37."""
    crc = 0xFFFF
    for b in bytes(data):
        crc = (crc >> 8) ^ _CRC_TABLE[(crc ^ b) & 0xFF]
    return crc


def append_crc(body: bytes) -> bytes:
    """``body`` followed by its CRC, low byte first."""
    crc = crc16_modbus(body)
    return bytes(body) + bytes((crc & 0xFF, crc >> 8))


def frame_crc_ok(frame: bytes) -> bool:
    """True if the last two bytes of ``frame`` are the CRC (low byte first) of the rest."""
    if len(frame) < 3:
        return False
    return crc16_modbus(frame[:-2]) == frame[-2] | (frame[-1] << 8)


def _check_crc(frame: bytes, what: str, port: Optional[str]) -> None:
    want = crc16_modbus(frame[:-2])
    got = frame[-2] | (frame[-1] << 8)
    if want != got:
        raise ChecksumError(
            f"CRC mismatch in {what}: expected {want & 0xFF:02X} {want >> 8:02X}, "
            f"received {frame[-2]:02X} {frame[-1]:02X}", port=port, data=bytes(frame))


# ------------------------------------------------------------------------------------------------ master side

def _u16(value: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFFFF:
        raise ValueError(f"{what} must be an integer in [0, 65535], got {value!r}")
    return value


def encode_read_request(register: int, count: int = 1, slave: int = SLAVE_ADDRESS,
                        function_code: int = FC_READ_HOLDING) -> bytes:
    """FC 0x03 (or 0x04) read of ``count`` registers from ``register``: 8 bytes with CRC."""
    _u16(register, "register")
    if not 1 <= count <= 125:
        raise ValueError(f"register count must be in [1, 125], got {count!r}")
    return append_crc(struct.pack(">BBHH", slave, function_code, register, count))


def encode_write_request(register: int, value: int, slave: int = SLAVE_ADDRESS) -> bytes:
    """FC 0x06 write of one 16-bit ``value`` to ``register``: 8 bytes with CRC."""
    _u16(register, "register")
    _u16(value, "register value")
    return append_crc(struct.pack(">BBHH", slave, FC_WRITE_SINGLE, register, value))


def read_response_length(count: int) -> int:
    """Length of a normal FC 0x03 reply carrying ``count`` registers."""
    return 5 + 2 * count


def _raise_exception_response(frame: bytes, function_code: int, port: Optional[str]) -> None:
    code = frame[2]
    meaning = EXCEPTION_MEANINGS.get(code, "unknown exception code")
    raise ModbusExceptionError(
        f"sensor answered function 0x{function_code:02X} with Modbus exception 0x{code:02X} ({meaning})",
        function_code=function_code, code=code, port=port, data=bytes(frame))


def _check_header(frame: bytes, slave: int, function_code: int, port: Optional[str]) -> None:
    """Address and function code of a reply that has already passed its CRC check."""
    if frame[0] != slave:
        raise FrameError(f"reply from slave address 0x{frame[0]:02X}, expected 0x{slave:02X}",
                         port=port, data=bytes(frame))
    if frame[1] == function_code | EXCEPTION_FLAG and len(frame) == EXCEPTION_RESPONSE_LENGTH:
        _raise_exception_response(frame, function_code, port)
    if frame[1] != function_code:
        raise FrameError(f"reply with function code 0x{frame[1]:02X}, expected 0x{function_code:02X}",
                         port=port, data=bytes(frame))


def decode_read_response(frame: bytes, count: int, slave: int = SLAVE_ADDRESS,
                         function_code: int = FC_READ_HOLDING, port: Optional[str] = None) -> bytes:
    """The data bytes (``2 * count``) of a read reply.

    Raises :class:`ChecksumError` (bad CRC), :class:`ModbusExceptionError` (an exception reply) or
    :class:`FrameError` (wrong length, address, function code or byte count).
    """
    frame = bytes(frame)
    want_len = read_response_length(count)
    if len(frame) not in (want_len, EXCEPTION_RESPONSE_LENGTH):
        raise FrameError(f"read reply of {len(frame)} bytes, expected {want_len}", port=port, data=frame)
    _check_crc(frame, "read reply", port)
    _check_header(frame, slave, function_code, port)
    if len(frame) != want_len or frame[2] != 2 * count:
        raise FrameError(f"read reply with byte count {frame[2]}, expected {2 * count}",
                         port=port, data=frame)
    return frame[3:-2]


def check_write_echo(request: bytes, reply: bytes, port: Optional[str] = None) -> None:
    """A FC 0x06 reply must be a byte-identical echo of ``request``.

    Raises :class:`ChecksumError`, :class:`ModbusExceptionError` or :class:`FrameError` (echo mismatch).
    """
    reply = bytes(reply)
    if len(reply) not in (WRITE_RESPONSE_LENGTH, EXCEPTION_RESPONSE_LENGTH):
        raise FrameError(f"write reply of {len(reply)} bytes, expected the {WRITE_RESPONSE_LENGTH}-byte echo "
                         f"{hexbytes(request)}", port=port, data=reply)
    _check_crc(reply, "write reply", port)
    _check_header(reply, request[0], request[1], port)
    if reply != bytes(request):
        raise FrameError(f"write echo mismatch: sent {hexbytes(request)}, received {hexbytes(reply)}",
                         port=port, data=reply)


def expected_reply_length(request: bytes, first_two: bytes) -> int:
    """How many bytes the reply to ``request`` has, judged from its first two bytes (an exception reply is
    shorter). Used by a transport to know when a reply is complete."""
    if len(first_two) >= 2 and first_two[1] & EXCEPTION_FLAG:
        return EXCEPTION_RESPONSE_LENGTH
    if request[1] == FC_WRITE_SINGLE:
        return WRITE_RESPONSE_LENGTH
    count = (request[4] << 8) | request[5]
    return read_response_length(count)


def decode_registers(data: bytes) -> Tuple[int, ...]:
    """Big-endian 16-bit registers."""
    if len(data) % 2:
        raise ValueError(f"register data must have an even length, got {len(data)} bytes")
    return struct.unpack(f">{len(data) // 2}H", bytes(data))


def decode_firmware(word: int) -> Tuple[int, int]:
    """Register 0x0020: ``(major, minor)`` from the high and low byte."""
    return (word >> 8) & 0xFF, word & 0xFF


def decode_measurement(data: bytes) -> Tuple[float, float, float]:
    """12 bytes -> ``(co2_ppm, temperature_c, humidity_rh)``: three big-endian IEEE-754 binary32 floats."""
    if len(data) != MEASUREMENT_BYTES:
        raise ValueError(f"a measurement is {MEASUREMENT_BYTES} bytes, got {len(data)}")
    co2, t, rh = struct.unpack(">fff", bytes(data))
    return co2, t, rh


def check_measurement(co2_ppm: float, temperature_c: float, humidity_rh: float, raw: bytes,
                      port: Optional[str] = None) -> Tuple[float, float]:
    """Judge one measurement; return ``(temperature_c, humidity_rh)`` with an invalid value replaced by NaN.

    CO2 decides whether the sample is usable: :class:`InvalidReadingError` (naming the value and the raw bytes)
    for a NaN, infinite or out-of-range CO2 (0..40000 ppm) and for EXACTLY 0.0 ppm, which this sensor's firmware
    reports as the first reading after a (re)start rather than as a measurement (real air never reads 0). A NaN
    or out-of-range temperature (-40..70 C) or humidity (0..100 %RH) does not discard a valid CO2 value: that
    field comes back as NaN (docs/drivers.md)."""
    name, unit = "CO2", "ppm"
    lo, hi = CO2_RANGE_PPM
    if not math.isfinite(co2_ppm):
        raise InvalidReadingError(f"{name} reading is {co2_ppm!r} (not finite)", port=port, data=bytes(raw))
    if not lo <= co2_ppm <= hi:
        raise InvalidReadingError(f"{name} reading {co2_ppm!r} {unit} is outside [{lo:g}, {hi:g}] {unit}",
                                  port=port, data=bytes(raw))
    if co2_ppm == 0.0:
        raise InvalidReadingError("CO2 reading is exactly 0.0 ppm: the SCD30's first reading after a (re)start, "
                                  "not a measurement", port=port, data=bytes(raw))
    out = []
    for value, (vlo, vhi) in ((temperature_c, TEMPERATURE_RANGE_C), (humidity_rh, HUMIDITY_RANGE_RH)):
        out.append(float(value) if math.isfinite(value) and vlo <= value <= vhi else math.nan)
    return out[0], out[1]


# ------------------------------------------------------------------------------------------------- slave side

@dataclass(frozen=True)
class ModbusRequest:
    """An 8-byte request as the slave sees it: ``value`` is the count for reads, the data for writes."""

    slave: int
    function_code: int
    register: int
    value: int
    raw: bytes


def decode_request(frame: bytes) -> Optional[ModbusRequest]:
    """An 8-byte request, or None if its CRC is wrong (a real slave stays silent then)."""
    frame = bytes(frame)
    if len(frame) != REQUEST_LENGTH or not frame_crc_ok(frame):
        return None
    slave, fc, register, value = struct.unpack(">BBHH", frame[:6])
    return ModbusRequest(slave, fc, register, value, frame)


def encode_read_response(data: bytes, slave: int = SLAVE_ADDRESS,
                         function_code: int = FC_READ_HOLDING) -> bytes:
    """Slave reply to a read: ``addr fc nbytes data crc``."""
    return append_crc(bytes((slave, function_code, len(data))) + bytes(data))


def encode_exception_response(function_code: int, code: int, slave: int = SLAVE_ADDRESS) -> bytes:
    """Slave error reply: ``addr fc|0x80 code crc``."""
    return append_crc(bytes((slave, (function_code | EXCEPTION_FLAG) & 0xFF, code)))


def encode_registers(values) -> bytes:
    """16-bit registers, big-endian."""
    vals = [int(v) & 0xFFFF for v in values]
    return struct.pack(f">{len(vals)}H", *vals)


def encode_measurement(co2_ppm: float, temperature_c: float, humidity_rh: float) -> bytes:
    """Three big-endian binary32 floats (the inverse of :func:`decode_measurement`)."""
    return struct.pack(">fff", co2_ppm, temperature_c, humidity_rh)
