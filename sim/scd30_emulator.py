"""A Sensirion SCD30 on the slave side of a pty, speaking Modbus RTU (hardware-protocols.md section 2.3).

Sensor model. While continuous measurement runs, a measurement is taken every interval (register 0x0025,
seconds of the injected clock divided by ``speedup``). At each measurement instant t_k the emulator samples
``co2_source()`` once (x_k, the instantaneous CO2 at the robot, held over the interval that just ended) and
updates the SCD30's first-order response exactly::

    y_k = x_k + (y_{k-1} - x_k) * exp(-(t_k - t_{k-1}) / tau63_s)

so after a step between two samples the n-th sample has moved 1 - exp(-n * interval / tau63_s) of the way. The
reading is ``y_k`` plus the forced-recalibration offset plus Gaussian noise of std ``repeatability_ppm`` (the
datasheet's +-10 ppm taken as one sigma), clipped at 0; the filter is first set to the source's value when
measurement starts. The low-pass also attenuates fast source noise: white noise of variance s^2 comes out with
variance s^2 * a / (2 - a), a = 1 - exp(-interval / tau63_s) (about 0.05 at 2 s / 20 s).

Time advances lazily: every request and every idle tick of the thread first processes the measurement instants
that the clock has passed, so a :class:`sim.clock.SimClock` shared with the driver gives exact, fast runs.
``co2_source`` is called from the emulator thread (under its lock), once per measurement.

Protocol: FC 03 (and 04) reads of the register table, FC 06 writes answered by a byte-identical echo, an
unknown or read-only register -> exception 02, a value out of range -> exception 03, another function code ->
exception 01, a request with a bad CRC or for another slave address -> no reply (as a real slave). Framing is
RTU's: a frame ends at a silence on the line (one ``tick_s`` here), so a request of any length (an 11-byte
FC 16 write, a 4-byte FC 07) is judged whole; an 8-byte FC 03/04/06 request is served as soon as it is complete
and valid.

Fault knobs (:class:`SCD30Faults`) are plain attributes the thread reads on every request: set them between
driver calls while it runs.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np

from drivers.interfaces import Clock, MonotonicClock
from drivers.scd30 import protocol as p
from fieldste.sensor import sample_measurement
from sim.ptylink import PtyLink
from sim.world import PlumeWorld

THREAD_NAME = "fieldste-scd30-emu"


@dataclass
class SCD30Faults:
    """Fault knobs. The ``*_replies`` / ``*_readings`` counters apply to the next N replies (N measurement
    replies) and count down to 0."""

    drop_replies: int = 0            # execute the request but send nothing
    corrupt_crc_replies: int = 0     # flip both CRC bytes of the reply
    garbage_replies: int = 0         # send ``garbage`` just before the reply
    garbage: bytes = b"\x00\xff\xa5\x5a"
    delay_s: float = 0.0             # wait this long (wall time) before every reply while > 0
    nan_readings: int = 0            # measurement replies report CO2 = NaN
    negative_readings: int = 0       # ... CO2 = negative_ppm
    negative_ppm: float = -25.0
    out_of_range_readings: int = 0   # ... CO2 = out_of_range_ppm
    out_of_range_ppm: float = 45000.0
    disconnected: bool = False       # sensor unplugged behind the adapter: requests vanish, nothing answers
    zero_after_start: bool = False   # the first sample after each start / soft reset reads exactly 0.0 ppm
    bad_climate_readings: int = 0    # ... temperature = 200 C and RH = NaN, with a valid CO2


def plume_co2_source(world: PlumeWorld, sigma_env: float, beta: float, rng: np.random.Generator,
                     clip_at_zero: bool = False) -> Callable[[], float]:
    """A ``co2_source`` for :class:`SCD30Emulator`: at the robot's current true position, one noisy plume
    reading (eq. 3-8, :func:`fieldste.sensor.sample_measurement`, ``sigma_env`` in mg/m^3) converted to ppm
    over the world's background (:meth:`sim.world.PlumeWorld.co2_ppm_at`)."""

    def source() -> float:
        x, y, _ = world.robot.get()
        c = world.concentration_mg_m3(x, y)
        z = float(sample_measurement(c, sigma_env, beta, rng, clip_at_zero))
        return world.co2_ppm_at(x, y, z)

    return source


class RegisterError(Exception):
    """A register access the sensor refuses; ``code`` is the Modbus exception it answers with (02 address,
    03 value). The I2C front end (:mod:`sim.scd30_i2c_emulator`) NACKs instead."""

    def __init__(self, code: int):
        super().__init__(code)
        self.code = code


_READABLE = frozenset((p.REG_FIRMWARE_VERSION, p.REG_MEASUREMENT_INTERVAL, p.REG_DATA_READY,
                       *range(p.REG_READ_MEASUREMENT, p.REG_READ_MEASUREMENT + p.MEASUREMENT_REGISTERS),
                       p.REG_ALTITUDE, p.REG_FORCED_RECALIBRATION, p.REG_ASC, p.REG_TEMPERATURE_OFFSET))


class SCD30Emulator:
    """An SCD30 Modbus slave on a pty, run by a thread named ``fieldste-scd30-emu``.

    ``start()`` returns the port path for the driver; ``stop()`` (idempotent) joins the thread and closes the
    pty. ``interval_s`` / ``continuous`` are the NVM state it powers up with. ``speedup`` > 1 shortens the
    measurement interval in clock time (tests only; ``tau63_s`` is not scaled).
    """

    def __init__(self, co2_source: Callable[[], float], *, clock: Optional[Clock] = None,
                 faults: Optional[SCD30Faults] = None, seed: Optional[int] = None,
                 rng: Optional[np.random.Generator] = None, tau63_s: float = 20.0,
                 repeatability_ppm: float = 10.0,
                 temperature_c: float = 25.0, humidity_rh: float = 45.0, interval_s: int = 2,
                 continuous: bool = False, speedup: float = 1.0, firmware: Tuple[int, int] = (3, 66),
                 boot_time_s: float = 1.5, slave: int = p.SLAVE_ADDRESS, tick_s: float = 0.02):
        if not tau63_s > 0 or not speedup > 0 or repeatability_ppm < 0:
            raise ValueError("tau63_s and speedup must be > 0 and repeatability_ppm >= 0")
        if not p.INTERVAL_MIN_S <= interval_s <= p.INTERVAL_MAX_S:
            raise ValueError(f"interval_s must be in [{p.INTERVAL_MIN_S}, {p.INTERVAL_MAX_S}], "
                             f"got {interval_s!r}")
        self.co2_source = co2_source
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.faults = faults if faults is not None else SCD30Faults()
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.tau63_s = float(tau63_s)
        self.repeatability_ppm = float(repeatability_ppm)
        self.temperature_c = float(temperature_c)
        self.humidity_rh = float(humidity_rh)
        self.speedup = float(speedup)
        self.firmware = firmware
        self.boot_time_s = float(boot_time_s)
        self.slave = slave
        self.tick_s = float(tick_s)
        # registers / state (guarded by _lock)
        self.interval_s = int(interval_s)
        self.running = False
        self.pressure_mbar = 0
        self.asc_enabled = False
        self.frc_ppm = 400
        self.temperature_offset_cc = 0      # 0.01 C
        self.altitude_m = 0
        self.filtered_ppm: Optional[float] = None
        self.calibration_offset_ppm = 0.0
        self.samples_taken = 0
        self.requests_seen = 0
        self.bad_crc_requests = 0
        self.writes: List[Tuple[int, int]] = []   # (register, value) of every accepted FC 06 write
        self._data_ready = False
        self._zero_next = False
        self._sample = p.encode_measurement(0.0, 0.0, 0.0)
        self._next_t = math.inf
        self._last_t = 0.0
        self._boot_until = -math.inf
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._hangup = threading.Event()
        self._hung_up = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._link: Optional[PtyLink] = None
        self.port: Optional[str] = None
        if continuous:
            self._start_measuring(self.clock.now())

    # ------------------------------------------------------------------------------------------- lifecycle

    def start(self) -> str:
        """Open the pty and start the thread; returns the port path. A no-op (same port) if running."""
        if self._thread is not None:
            return self.port  # type: ignore[return-value]
        self._link = PtyLink()
        self.port = self._link.port
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=THREAD_NAME, daemon=True)
        self._thread.start()
        return self.port

    def stop(self) -> None:
        """Stop and join the thread, close the pty. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._link is not None:
            self._link.close()
            self._link = None

    def hang_up(self) -> None:
        """Close the pty master from the emulator thread (adapter pulled out): the driver's port fails."""
        if self._thread is None:
            return
        self._hangup.set()
        self._hung_up.wait(5.0)

    def __enter__(self) -> SCD30Emulator:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------------------------------- model

    @property
    def period_s(self) -> float:
        """Measurement period in clock seconds."""
        return self.interval_s / self.speedup

    @property
    def data_ready(self) -> bool:
        with self._lock:
            return self._data_ready

    def _start_measuring(self, now: float) -> None:
        self._zero_next = True
        self.running = True
        self._last_t = now
        self._next_t = now + self.period_s
        if self.filtered_ppm is None:
            self.filtered_ppm = float(self.co2_source())

    def advance(self, now: Optional[float] = None) -> None:
        """Take every measurement whose instant the clock has passed."""
        with self._lock:
            now = self.clock.now() if now is None else now
            while self.running and now >= self._next_t:
                t_k = self._next_t
                behind = int((now - t_k) // self.period_s)
                if behind > 100:  # a long jump of a simulated clock: decay over the gap in one step
                    t_k += behind * self.period_s
                self._measure(t_k)

    def _measure(self, t_k: float) -> None:
        x = float(self.co2_source())
        y = x if self.filtered_ppm is None else self.filtered_ppm
        self.filtered_ppm = x + (y - x) * math.exp(-(t_k - self._last_t) / self.tau63_s)
        co2 = self.filtered_ppm + self.calibration_offset_ppm
        if self.repeatability_ppm > 0:
            co2 += self.repeatability_ppm * float(self.rng.standard_normal())
        t_c = self.temperature_c - self.temperature_offset_cc / 100.0
        if self._zero_next and self.faults.zero_after_start:
            co2 = 0.0
        self._zero_next = False
        self._sample = p.encode_measurement(max(co2, 0.0), t_c, self.humidity_rh)
        self._data_ready = True
        self.samples_taken += 1
        self._last_t = t_k
        self._next_t = t_k + self.period_s

    # ------------------------------------------------------------------------------------------- register model

    def read_registers(self, register: int, count: int, now: Optional[float] = None) -> bytes:
        """The sensor model's register read (what both the Modbus and the I2C front ends serve): ``2 * count``
        bytes, after taking every measurement the clock has passed. Reading the measurement registers clears
        data-ready and applies the reading fault knobs. Raises :class:`RegisterError`."""
        with self._lock:
            self.advance(self.clock.now() if now is None else now)
            return self._read(register, count)

    def write_register(self, register: int, value: int, now: Optional[float] = None) -> None:
        """The sensor model's register write; raises :class:`RegisterError`."""
        with self._lock:
            now = self.clock.now() if now is None else now
            self.advance(now)
            self._write(register, value, now)
            self.writes.append((register, value))

    def booting(self, now: Optional[float] = None) -> bool:
        """True while the sensor reboots after a soft reset (it answers nothing)."""
        with self._lock:
            return (self.clock.now() if now is None else now) < self._boot_until

    # ------------------------------------------------------------------------------------------- protocol

    def handle_frame(self, frame: bytes, now: Optional[float] = None) -> Optional[bytes]:
        """The reply to one received frame (None: stay silent), before fault injection on the wire."""
        with self._lock:
            now = self.clock.now() if now is None else now
            self.requests_seen += 1
            req = p.decode_request(frame)
            if req is None:
                frame = bytes(frame)
                if len(frame) >= 4 and p.frame_crc_ok(frame) and frame[0] == self.slave \
                        and frame[1] not in (p.FC_READ_HOLDING, p.FC_READ_INPUT, p.FC_WRITE_SINGLE) \
                        and now >= self._boot_until:
                    return p.encode_exception_response(frame[1], p.EXC_ILLEGAL_FUNCTION, self.slave)
                self.bad_crc_requests += 1
                return None
            if req.slave != self.slave or now < self._boot_until:
                return None
            self.advance(now)
            try:
                if req.function_code in (p.FC_READ_HOLDING, p.FC_READ_INPUT):
                    return p.encode_read_response(self._read(req.register, req.value), self.slave,
                                                  req.function_code)
                if req.function_code == p.FC_WRITE_SINGLE:
                    self._write(req.register, req.value, now)
                    self.writes.append((req.register, req.value))
                    return req.raw
                raise RegisterError(p.EXC_ILLEGAL_FUNCTION)
            except RegisterError as exc:
                return p.encode_exception_response(req.function_code, exc.code, self.slave)

    def _read(self, register: int, count: int) -> bytes:
        if not 1 <= count <= 125:
            raise RegisterError(p.EXC_ILLEGAL_DATA_VALUE)
        addrs = range(register, register + count)
        if any(a not in _READABLE for a in addrs):
            raise RegisterError(p.EXC_ILLEGAL_DATA_ADDRESS)
        m0 = p.REG_READ_MEASUREMENT
        words: List[int] = []
        meas: Optional[Tuple[int, ...]] = None
        for a in addrs:
            if m0 <= a < m0 + p.MEASUREMENT_REGISTERS:
                if meas is None:
                    meas = p.decode_registers(self._measurement_bytes())
                    self._data_ready = False
                words.append(meas[a - m0])
            else:
                words.append(self._word(a))
        return p.encode_registers(words)

    def _word(self, register: int) -> int:
        values: Dict[int, int] = {
            p.REG_FIRMWARE_VERSION: (self.firmware[0] << 8) | self.firmware[1],
            p.REG_MEASUREMENT_INTERVAL: self.interval_s,
            p.REG_DATA_READY: 1 if self._data_ready else 0,
            p.REG_ALTITUDE: self.altitude_m,
            p.REG_FORCED_RECALIBRATION: self.frc_ppm,
            p.REG_ASC: 1 if self.asc_enabled else 0,
            p.REG_TEMPERATURE_OFFSET: self.temperature_offset_cc,
        }
        return values[register]

    def _measurement_bytes(self) -> bytes:
        f = self.faults
        co2: Optional[float] = None
        if f.nan_readings > 0:
            f.nan_readings -= 1
            co2 = math.nan
        elif f.negative_readings > 0:
            f.negative_readings -= 1
            co2 = f.negative_ppm
        elif f.out_of_range_readings > 0:
            f.out_of_range_readings -= 1
            co2 = f.out_of_range_ppm
        real_co2, t_c, rh = p.decode_measurement(self._sample)
        if f.bad_climate_readings > 0:
            f.bad_climate_readings -= 1
            t_c, rh = 200.0, math.nan
            co2 = real_co2 if co2 is None else co2
        if co2 is None:
            return self._sample
        return p.encode_measurement(co2, t_c, rh)

    def _write(self, register: int, value: int, now: float) -> None:
        if register == p.REG_MEASUREMENT_INTERVAL:
            _require(p.INTERVAL_MIN_S <= value <= p.INTERVAL_MAX_S)
            self.interval_s = value
            if self.running:
                self._next_t = now + self.period_s
        elif register == p.REG_START_CONTINUOUS:
            _require(value == 0 or p.PRESSURE_MIN_MBAR <= value <= p.PRESSURE_MAX_MBAR)
            self.pressure_mbar = value
            if not self.running:
                self._start_measuring(now)
        elif register == p.REG_STOP_CONTINUOUS:
            _require(value == 1)
            self.running = False
            self._next_t = math.inf
        elif register == p.REG_SOFT_RESET:
            _require(value == 1)
            self._boot_until = now + self.boot_time_s
            self._data_ready = False
            self._zero_next = True
            self._sample = p.encode_measurement(0.0, 0.0, 0.0)
            if self.running:  # continuous mode is in NVM: it resumes after the boot
                self._last_t = self._boot_until
                self._next_t = self._boot_until + self.period_s
        elif register == p.REG_FORCED_RECALIBRATION:
            _require(p.FRC_MIN_PPM <= value <= p.FRC_MAX_PPM)
            self.frc_ppm = value
            if self.filtered_ppm is not None:
                self.calibration_offset_ppm = value - self.filtered_ppm
        elif register == p.REG_ASC:
            _require(value in (0, 1))
            self.asc_enabled = value == 1
        elif register == p.REG_TEMPERATURE_OFFSET:
            self.temperature_offset_cc = value
        elif register == p.REG_ALTITUDE:
            self.altitude_m = value
        else:
            raise RegisterError(p.EXC_ILLEGAL_DATA_ADDRESS)

    # ------------------------------------------------------------------------------------------- thread

    def _run(self) -> None:
        link = self._link
        assert link is not None
        buf = bytearray()
        while not self._stop.is_set():
            if self._hangup.is_set():
                link.close()
                self._hung_up.set()
                self._stop.wait(self.tick_s)
                continue
            data = link.read(256, timeout_s=self.tick_s)
            self.advance()
            if not data:
                if buf:                       # silence ends the frame (RTU): judge it whole
                    self._serve(link, bytes(buf))
                    buf.clear()
                continue
            buf += data
            while len(buf) >= p.REQUEST_LENGTH:
                req = p.decode_request(bytes(buf[:p.REQUEST_LENGTH]))
                if req is None or req.function_code not in (p.FC_READ_HOLDING, p.FC_READ_INPUT,
                                                            p.FC_WRITE_SINGLE):
                    break                     # not a complete FC 03/04/06 request: wait for the silence
                frame = bytes(buf[:p.REQUEST_LENGTH])
                del buf[:p.REQUEST_LENGTH]
                self._serve(link, frame)

    def _serve(self, link: PtyLink, frame: bytes) -> None:
        f = self.faults
        if f.disconnected:
            return
        reply = self.handle_frame(frame)
        if reply is None:
            return
        if f.drop_replies > 0:
            f.drop_replies -= 1
            return
        if f.corrupt_crc_replies > 0:
            f.corrupt_crc_replies -= 1
            reply = reply[:-2] + bytes(b ^ 0xFF for b in reply[-2:])
        if f.garbage_replies > 0:
            f.garbage_replies -= 1
            reply = bytes(f.garbage) + reply
        if f.delay_s > 0 and self._stop.wait(f.delay_s):
            return
        try:
            link.write(reply)
        except OSError:
            pass


def _require(ok: bool) -> None:
    if not ok:
        raise RegisterError(p.EXC_ILLEGAL_DATA_VALUE)
