"""SCD30 CO2 sensor over Modbus RTU: a :class:`drivers.interfaces.GasSensor`.

Transport: a small Modbus RTU master on pyserial with the codecs of :mod:`drivers.scd30.protocol`, not
minimalmodbus. minimalmodbus folds a CRC failure, a wrong address and a short frame into one
``InvalidResponseError`` whose message shows Python ``bytes`` reprs, keeps no raw bytes for an error to
carry, and sleeps on ``time.sleep``/``time.monotonic`` of its own. Here each failure maps to one class of
:mod:`drivers.errors` with the port and the frame in hex, and the driver owns the recovery (flush, drain,
retry).

Timing. The wait for a new sample (``read``) polls data-ready through the injected clock, so a
:class:`sim.clock.SimClock` runs it in simulated time. The per-request ``response_timeout_s`` and the
``open_timeout_s`` bound blocking port reads and are therefore wall time.

Recovery. Before each request the input buffer is flushed (a late reply or line noise cannot pass for the
answer); after a bad reply the line is drained until it goes quiet. Only timeouts are retried (``retries``
extra attempts; every SCD30 request is idempotent); a CRC, frame or exception error is raised at once and the
next call starts clean.

First sample. The SCD30's first reading after a (re)start can be exactly 0 ppm (widely reported for its firmware),
so the first sample that becomes ready after ``start_continuous()`` or ``soft_reset()`` (``open()`` calls the
former) is read and dropped (``samples_discarded`` counts them), and an exact 0.0 ppm is an
:class:`InvalidReadingError` whenever it comes. A NaN or out-of-range temperature or humidity leaves that field
NaN and keeps the CO2 value.

The port is opened with ``exclusive=True`` (an advisory ``flock`` on POSIX): a second process (``mission
--check`` beside a running mission) gets a clear :class:`ConnectionLostError` instead of sharing the line.

``close()`` only closes the port: it does not stop continuous measurement. The SCD30 keeps the continuous-mode
flag and interval in non-volatile memory and resumes measuring at the next boot anyway, so stopping would not
leave it in a known state; the next ``open()`` (re)starts it with this driver's settings.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable, Optional, Tuple, TypeVar

import serial

from drivers.errors import (
    ChecksumError,
    ConnectionLostError,
    DeviceTimeoutError,
    DriverStateError,
    FrameError,
    HostDetectedError,
    hexbytes,
)
from drivers.interfaces import Clock, GasSample, MonotonicClock
from drivers.scd30 import protocol as p

T = TypeVar("T")
S = TypeVar("S", bound="FreshReads")

_CLOCK_EPS_S = 1e-9

try:  # a vanished tty also surfaces as termios.error from pyserial's flush calls
    import termios
    _PORT_ERRORS: Tuple[type, ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # pragma: no cover - not POSIX
    _PORT_ERRORS = (serial.SerialException, OSError)


class FreshReads:
    """What both SCD30 transports share (Modbus here, I2C in :mod:`drivers.scd30.i2c_driver`): ``GasSensor.read``,
    the start-up once the transport is open, and the context manager. A subclass provides ``open``, ``close``,
    ``_require_open``, ``_wait_for_firmware``, ``get_interval``, ``set_interval``, ``start_continuous``,
    ``data_ready``, ``_drop_measurement``, ``read_measurement``, ``_clock``, ``poll_s``, ``interval_s``,
    ``pressure_mbar`` and ``url``, and calls ``_started()`` after every start or reset command."""

    _clock: Clock
    poll_s: float
    url: str
    _discard_next: bool = False
    samples_discarded: int = 0

    interval_s: int
    pressure_mbar: int

    def open(self) -> None: ...
    def close(self) -> None: ...
    def _require_open(self) -> object: ...
    def _wait_for_firmware(self) -> Tuple[int, int]: ...
    def get_interval(self) -> int: ...
    def set_interval(self, interval_s: int) -> None: ...
    def start_continuous(self, pressure_mbar: int = 0) -> None: ...
    def data_ready(self) -> bool: ...
    def _drop_measurement(self) -> None: ...
    def read_measurement(self) -> GasSample: ...

    def _started(self) -> None:
        self._discard_next = True

    def _start_up(self) -> None:
        """After the transport opened: wait for the firmware, set the interval if the NVM holds another, start
        continuous measurement; on any failure close again and re-raise."""
        try:
            self._wait_for_firmware()
            if self.get_interval() != self.interval_s:
                self.set_interval(self.interval_s)
            self.start_continuous(self.pressure_mbar)
        except BaseException:
            self.close()
            raise

    def __enter__(self: S) -> S:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def read(self, timeout_s: float) -> GasSample:
        """The first sample measured after this call began, waiting up to ``timeout_s`` on the clock.

        A sample already pending when the call starts was measured before it and is read and discarded (this
        clears data-ready), and so is the first sample after a (re)start (module docstring). Raises
        :class:`DeviceTimeoutError` if no new sample comes in time, :class:`InvalidReadingError` for a NaN,
        out-of-range or exactly-zero CO2 value, or the link error of a failed request.
        """
        if not (isinstance(timeout_s, (int, float)) and math.isfinite(timeout_s) and timeout_s >= 0):
            raise ValueError(f"timeout_s must be a finite number >= 0, got {timeout_s!r}")
        self._require_open()
        deadline = self._clock.now() + timeout_s
        if self.data_ready():
            self._drop_measurement()                     # stale: measured before the call
            if self._discard_next:                       # it was also the first sample after a start
                self._discard_next = False
                self.samples_discarded += 1
        while True:
            if self.data_ready():
                if not self._discard_next:
                    return self.read_measurement()
                self._drop_measurement()                 # the first after a start (maybe 0 ppm)
                self._discard_next = False
                self.samples_discarded += 1
                continue
            remaining = deadline - self._clock.now()
            if remaining <= _CLOCK_EPS_S:   # a clock may not advance by less (SimClock: 1e-12 s)
                raise DeviceTimeoutError(f"no new measurement within {timeout_s:g} s (data-ready stayed 0)",
                                         port=self.url)
            self._clock.sleep(min(self.poll_s, remaining))


class SCD30Sensor(FreshReads):
    """Sensirion SCD30 (SparkFun SEN-15112, SEL pulled high) on a serial URL (device path, pty, ``socket://``).

    Construction does no I/O. ``open()`` opens the port, waits up to ``open_timeout_s`` for the firmware
    version, sets the measurement interval (written only if it differs: it lives in NVM) and starts continuous
    measurement at ``pressure_mbar`` (0: no pressure compensation). ``read(timeout_s)`` returns a sample
    measured after the call began.
    """

    def __init__(self, url: str, clock: Optional[Clock] = None, slave: int = p.SLAVE_ADDRESS,
                 interval_s: int = 2, pressure_mbar: int = 0, response_timeout_s: float = 0.2,
                 open_timeout_s: float = 2.0, retries: int = 2, poll_s: float = 0.1, boot_s: float = 2.0):
        _check_interval(interval_s)
        _check_pressure(pressure_mbar)
        if not 1 <= slave <= 247:
            raise ValueError(f"slave address must be in [1, 247], got {slave!r}")
        for name, v in (("response_timeout_s", response_timeout_s), ("open_timeout_s", open_timeout_s),
                        ("poll_s", poll_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be a non-negative integer, got {retries!r}")
        if not (math.isfinite(boot_s) and boot_s >= 0):
            raise ValueError(f"boot_s must be >= 0, got {boot_s!r}")
        self.url = url
        self.slave = slave
        self.interval_s = interval_s
        self.pressure_mbar = pressure_mbar
        self.response_timeout_s = float(response_timeout_s)
        self.open_timeout_s = float(open_timeout_s)
        self.retries = retries
        self.poll_s = float(poll_s)
        self.boot_s = float(boot_s)
        self._clock: Clock = clock if clock is not None else MonotonicClock()
        self._slice_s = min(0.02, self.response_timeout_s)
        self._ser: Optional[serial.SerialBase] = None
        self._lock = threading.RLock()
        self._discard_next = False
        self.samples_discarded = 0

    # ------------------------------------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Open the port and verify the sensor; a no-op if already open."""
        if self._ser is not None:
            return
        try:
            ser = serial.serial_for_url(self.url, baudrate=p.BAUDRATE, bytesize=serial.EIGHTBITS,
                                        parity=serial.PARITY_NONE, stopbits=serial.STOPBITS_ONE,
                                        timeout=self._slice_s,
                                        write_timeout=max(1.0, self.response_timeout_s), exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            hint = (" (another process holds it: is a mission already running?)"
                    if "lock" in str(exc).lower() else "")
            raise ConnectionLostError(f"cannot open port: {exc}{hint}", port=self.url) from exc
        self._ser = ser
        self._start_up()

    def close(self) -> None:
        """Close the port (continuous measurement keeps running: see the module docstring). Idempotent."""
        with self._lock:
            ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except _PORT_ERRORS:
                pass

    @property
    def is_open(self) -> bool:
        return self._ser is not None

    # ------------------------------------------------------------------------------------------- commands

    def firmware_version(self) -> Tuple[int, int]:
        """Register 0x0020: ``(major, minor)``."""
        return p.decode_firmware(self._read_word(p.REG_FIRMWARE_VERSION))

    def set_interval(self, interval_s: int) -> None:
        """Measurement interval, 2-1800 s (stored in the sensor's NVM)."""
        _check_interval(interval_s)
        self._write_register(p.REG_MEASUREMENT_INTERVAL, interval_s)

    def get_interval(self) -> int:
        return self._read_word(p.REG_MEASUREMENT_INTERVAL)

    def start_continuous(self, pressure_mbar: int = 0) -> None:
        """Start (or re-parameterise) continuous measurement; ``pressure_mbar`` 700-1400, or 0 for none."""
        _check_pressure(pressure_mbar)
        self._write_register(p.REG_START_CONTINUOUS, pressure_mbar)
        self._started()

    def stop_continuous(self) -> None:
        self._write_register(p.REG_STOP_CONTINUOUS, 1)

    def data_ready(self) -> bool:
        """Register 0x0027: a measurement is waiting to be read."""
        return self._read_word(p.REG_DATA_READY) == 1

    def _drop_measurement(self) -> None:
        self._read_bytes(p.REG_READ_MEASUREMENT, p.MEASUREMENT_REGISTERS)

    def read_measurement(self) -> GasSample:
        """Read registers 0x0028-0x002D now (whether or not data-ready is set; it clears data-ready).
        Raises :class:`InvalidReadingError` with the value and the raw bytes for an invalid reading."""
        raw = self._read_bytes(p.REG_READ_MEASUREMENT, p.MEASUREMENT_REGISTERS)
        co2, t, rh = p.decode_measurement(raw)
        t, rh = p.check_measurement(co2, t, rh, raw, port=self.url)
        return GasSample(stamp_s=self._clock.now(), co2_ppm=float(co2), temperature_c=t, humidity_rh=rh)

    def soft_reset(self) -> None:
        """Reboot the sensor, wait ``boot_s`` on the clock, then up to ``open_timeout_s`` for it to answer.
        Its NVM settings (interval, continuous mode, ASC, offsets) survive."""
        self._write_register(p.REG_SOFT_RESET, 1)
        self._started()
        self._clock.sleep(self.boot_s)
        self._wait_for_firmware()

    def set_asc(self, enabled: bool) -> None:
        """Automatic self-calibration on/off (needs 7 days with 1 h of fresh air daily to converge)."""
        self._write_register(p.REG_ASC, 1 if enabled else 0)

    def get_asc(self) -> bool:
        return self._read_word(p.REG_ASC) == 1

    def forced_recalibration(self, reference_ppm: int) -> None:
        """Forced recalibration to a reference of 400-2000 ppm (run 2 min at a 2 s interval first)."""
        if isinstance(reference_ppm, bool) or not isinstance(reference_ppm, int) or \
                not p.FRC_MIN_PPM <= reference_ppm <= p.FRC_MAX_PPM:
            raise ValueError(f"FRC reference must be an integer in [{p.FRC_MIN_PPM}, {p.FRC_MAX_PPM}] ppm, "
                             f"got {reference_ppm!r}")
        self._write_register(p.REG_FORCED_RECALIBRATION, reference_ppm)

    def set_temperature_offset(self, offset_c: float) -> None:
        """Temperature offset in C (0-655.35, stored in units of 0.01 C; the sensor subtracts it)."""
        self._write_register(p.REG_TEMPERATURE_OFFSET, _u16_scaled(offset_c, 100, "temperature offset"))

    def get_temperature_offset(self) -> float:
        return self._read_word(p.REG_TEMPERATURE_OFFSET) / 100.0

    def set_altitude(self, altitude_m: int) -> None:
        """Altitude compensation in metres above sea level (ignored while a pressure is given)."""
        self._write_register(p.REG_ALTITUDE, _u16_scaled(altitude_m, 1, "altitude"))

    def get_altitude(self) -> int:
        return self._read_word(p.REG_ALTITUDE)

    # ------------------------------------------------------------------------------------------- transport

    def _require_open(self) -> serial.SerialBase:
        ser = self._ser
        if ser is None:
            raise DriverStateError("SCD30 driver used before open() or after close()", port=self.url)
        return ser

    def _read_bytes(self, register: int, count: int) -> bytes:
        request = p.encode_read_request(register, count, self.slave)
        return self._exchange(request, lambda reply: p.decode_read_response(reply, count, self.slave,
                                                                            port=self.url))

    def _read_word(self, register: int) -> int:
        return p.decode_registers(self._read_bytes(register, 1))[0]

    def _write_register(self, register: int, value: int) -> None:
        request = p.encode_write_request(register, value, self.slave)
        self._exchange(request, lambda reply: p.check_write_echo(request, reply, port=self.url))

    def _wait_for_firmware(self) -> Tuple[int, int]:
        """Ask for the firmware version until it answers or ``open_timeout_s`` (wall time) passes."""
        request = p.encode_read_request(p.REG_FIRMWARE_VERSION, 1, self.slave)
        deadline = time.monotonic() + self.open_timeout_s
        while True:
            try:
                data = self._exchange(request, lambda reply: p.decode_read_response(reply, 1, self.slave,
                                                                                    port=self.url), retries=0)
                return p.decode_firmware(p.decode_registers(data)[0])
            except ConnectionLostError:
                raise
            except HostDetectedError as exc:
                last = exc
            if time.monotonic() >= deadline:
                raise DeviceTimeoutError(
                    f"SCD30 (slave 0x{self.slave:02X}) did not answer the firmware request "
                    f"{hexbytes(request)} within {self.open_timeout_s:g} s; last error: {last}",
                    port=self.url)

    def _exchange(self, request: bytes, parse: Callable[[bytes], T], retries: Optional[int] = None) -> T:
        """Send ``request`` and parse its reply; retry a timeout ``retries`` times (default ``self.retries``)."""
        attempts = 1 + (self.retries if retries is None else retries)
        with self._lock:
            ser = self._require_open()
            for attempt in range(1, attempts + 1):
                try:
                    return parse(self._attempt(ser, request, attempt, attempts))
                except (ChecksumError, FrameError):
                    self._drain(ser)
                    raise
                except DeviceTimeoutError:
                    self._drain(ser)
                    if attempt == attempts:
                        raise
        raise AssertionError("unreachable")  # pragma: no cover

    def _attempt(self, ser: serial.SerialBase, request: bytes, attempt: int, attempts: int) -> bytes:
        """One request and its raw reply (complete by length; not yet checked beyond the first byte)."""
        try:
            ser.reset_input_buffer()
            ser.write(request)
            buf = bytearray()
            need = 2
            deadline = time.monotonic() + self.response_timeout_s
            while len(buf) < need and time.monotonic() < deadline:
                buf += ser.read(need - len(buf))
                if buf and buf[0] != self.slave:
                    buf += self._drain(ser)
                    raise FrameError(f"reply to {hexbytes(request)} starts with 0x{buf[0]:02X}, expected "
                                     f"the slave address 0x{self.slave:02X}", port=self.url, data=bytes(buf))
                if len(buf) >= 2:
                    need = p.expected_reply_length(request, bytes(buf[:2]))
        except _PORT_ERRORS as exc:
            raise ConnectionLostError(f"port failed during {hexbytes(request)}: {exc}",
                                      port=self.url) from exc
        if len(buf) < need:
            raise DeviceTimeoutError(
                f"no complete reply to {hexbytes(request)} within {self.response_timeout_s:g} s "
                f"(attempt {attempt} of {attempts}; expected {need} bytes, received {len(buf)})",
                port=self.url, data=bytes(buf))
        return bytes(buf)

    def _drain(self, ser: serial.SerialBase) -> bytes:
        """Read and drop bytes until the line is quiet for one read slice (at most ``response_timeout_s``)."""
        out = bytearray()
        deadline = time.monotonic() + self.response_timeout_s
        try:
            while time.monotonic() < deadline:
                chunk = ser.read(256)
                if not chunk:
                    break
                out += chunk
        except _PORT_ERRORS:
            pass
        return bytes(out)


def _check_interval(interval_s: int) -> None:
    if isinstance(interval_s, bool) or not isinstance(interval_s, int) or \
            not p.INTERVAL_MIN_S <= interval_s <= p.INTERVAL_MAX_S:
        raise ValueError(f"measurement interval must be an integer in [{p.INTERVAL_MIN_S}, "
                         f"{p.INTERVAL_MAX_S}] s, got {interval_s!r}")


def _check_pressure(pressure_mbar: int) -> None:
    if isinstance(pressure_mbar, bool) or not isinstance(pressure_mbar, int) or not (
            pressure_mbar == 0 or p.PRESSURE_MIN_MBAR <= pressure_mbar <= p.PRESSURE_MAX_MBAR):
        raise ValueError(f"ambient pressure must be 0 or an integer in [{p.PRESSURE_MIN_MBAR}, "
                         f"{p.PRESSURE_MAX_MBAR}] mbar, got {pressure_mbar!r}")


def _u16_scaled(value: float, scale: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    raw = int(round(value * scale))
    if not 0 <= raw <= 0xFFFF:
        raise ValueError(f"{what} {value!r} is out of range [0, {0xFFFF / scale:g}]")
    return raw
