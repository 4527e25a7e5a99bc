"""SCD30 CO2 sensor over I2C (SparkFun SEN-15112 as shipped: SEL low, Qwiic/I2C), a :class:`GasSensor`.

Transport: Sensirion's official driver, ``sensirion-i2c-scd30`` (``Scd30Device``) on ``sensirion-i2c-driver``
(``I2cConnection`` over ``LinuxI2cTransceiver`` on ``/dev/i2c-N``), with the channel set up as Sensirion's example
does: address 0x61, CRC-8 poly 0x31 init 0xFF. The bus speed (100 kHz at most, 50 kHz recommended) and clock
stretching are properties of the Jetson's I2C controller, set in its device tree, not here (docs/drivers.md).

Same behaviour as the Modbus :class:`drivers.scd30.driver.SCD30Sensor` (shared :class:`FreshReads`): ``open()``
waits up to ``open_timeout_s`` for the firmware version, writes the interval only if it differs (NVM), starts
continuous measurement at ``pressure_mbar``; ``read(timeout_s)`` returns a sample measured after the call began,
dropping the first sample after a start and refusing an exact 0 ppm.

Errors map onto :mod:`drivers.errors`: a CRC-8 mismatch is a :class:`ChecksumError`; no acknowledge (NACK,
``EREMOTEIO``/``ENXIO``/``EIO``/``ETIMEDOUT`` from the kernel) is a :class:`DeviceTimeoutError` (the sensor is
absent, booting or busy); a bus that vanished or cannot be opened is a :class:`ConnectionLostError` naming the
device (a permission error says to add the service user to the ``i2c`` group, deploy/README.md).

Timing: the driver's own waits (data-ready polling, open retries) use the injected clock. Sensirion's
``I2cConnection`` and ``LinuxI2cTransceiver`` sleep their fixed command delays in wall time (10 ms per command,
2 s after a soft reset); an injected ``transceiver`` (the emulator) receives those delays as ``read_delay``.
"""

from __future__ import annotations

import errno
import math
import struct
from typing import Any, Callable, Optional, Tuple, TypeVar

from drivers.errors import (
    ChecksumError,
    ConnectionLostError,
    DeviceTimeoutError,
    DriverStateError,
    FrameError,
    HostDetectedError,
)
from drivers.interfaces import Clock, GasSample, MonotonicClock
from drivers.scd30 import i2c_protocol as i2c
from drivers.scd30 import protocol as p
from drivers.scd30.driver import FreshReads, _check_interval, _check_pressure

T = TypeVar("T")
_NO_ACK_ERRNOS = (errno.EREMOTEIO, errno.ENXIO, errno.EIO, errno.ETIMEDOUT, errno.EAGAIN)
_OPEN_RETRY_S = 0.1


class SCD30I2cSensor(FreshReads):
    """Sensirion SCD30 on an I2C bus device (``/dev/i2c-1`` on the Jetson's 40-pin header, pins 3/5 on the
    Xavier NX dev kit as ``/dev/i2c-8``; check with ``i2cdetect -y -r N``: address 61).

    ``transceiver`` replaces ``LinuxI2cTransceiver(device)`` (tests pass :class:`sim.scd30_i2c_emulator.
    SCD30I2cEmulator`). Construction does no I/O and imports nothing from Sensirion's packages.
    """

    def __init__(self, device: str, clock: Optional[Clock] = None, address: int = i2c.ADDRESS,
                 interval_s: int = 2, pressure_mbar: int = 0, open_timeout_s: float = 2.0, poll_s: float = 0.1,
                 transceiver: Any = None):
        _check_interval(interval_s)
        _check_pressure(pressure_mbar)
        if isinstance(address, bool) or not isinstance(address, int) or not 0x08 <= address <= 0x77:
            raise ValueError(f"I2C address must be a 7-bit address in [0x08, 0x77], got {address!r}")
        for name, v in (("open_timeout_s", open_timeout_s), ("poll_s", poll_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        self.device = device
        self.url = device
        self.address = address
        self.interval_s = interval_s
        self.pressure_mbar = pressure_mbar
        self.open_timeout_s = float(open_timeout_s)
        self.poll_s = float(poll_s)
        self._clock: Clock = clock if clock is not None else MonotonicClock()
        self._given_transceiver = transceiver
        self._transceiver: Any = None
        self._dev: Any = None
        self._discard_next = False
        self.samples_discarded = 0

    # ------------------------------------------------------------------------------------------- lifecycle

    def open(self) -> None:
        """Open the bus and verify the sensor; a no-op if already open."""
        if self._dev is not None:
            return
        from sensirion_driver_adapters.i2c_adapter.i2c_channel import I2cChannel
        from sensirion_i2c_driver import I2cConnection, LinuxI2cTransceiver
        from sensirion_i2c_driver.crc_calculator import CrcCalculator
        from sensirion_i2c_scd30.device import Scd30Device
        try:
            if self._given_transceiver is not None:
                tr = self._given_transceiver
                tr.open()
            else:
                tr = LinuxI2cTransceiver(self.device)
        except OSError as exc:
            hint = (" (add the service user to the 'i2c' group: deploy/README.md)"
                    if exc.errno in (errno.EACCES, errno.EPERM) else "")
            raise ConnectionLostError(f"cannot open I2C bus: {exc}{hint}", port=self.device) from exc
        self._transceiver = tr
        channel = I2cChannel(I2cConnection(tr), slave_address=self.address, crc=CrcCalculator(8, 0x31, 0xFF, 0x00))
        self._dev = Scd30Device(channel)
        self._start_up()

    def close(self) -> None:
        """Close the bus device (continuous measurement keeps running, as with Modbus). Idempotent."""
        tr, self._transceiver, self._dev = self._transceiver, None, None
        if tr is not None:
            try:
                tr.close()
            except OSError:
                pass

    @property
    def is_open(self) -> bool:
        return self._dev is not None

    # ------------------------------------------------------------------------------------------- commands

    def firmware_version(self) -> Tuple[int, int]:
        major, minor = self._call("read firmware version (0xD100)", lambda d: d.read_firmware_version())
        return int(major), int(minor)

    def get_interval(self) -> int:
        return int(self._call("get measurement interval (0x4600)", lambda d: d.get_measurement_interval()))

    def set_interval(self, interval_s: int) -> None:
        _check_interval(interval_s)
        self._call(f"set measurement interval {interval_s} s (0x4600)",
                   lambda d: d.set_measurement_interval(interval_s))

    def start_continuous(self, pressure_mbar: int = 0) -> None:
        _check_pressure(pressure_mbar)
        self._call(f"start continuous measurement at {pressure_mbar} mbar (0x0010)",
                   lambda d: d.start_periodic_measurement(pressure_mbar))
        self._started()

    def stop_continuous(self) -> None:
        self._call("stop continuous measurement (0x0104)", lambda d: d.stop_periodic_measurement())

    def soft_reset(self) -> None:
        """Reboot the sensor (Sensirion's driver waits 2 s), then wait up to ``open_timeout_s`` for it."""
        self._call("soft reset (0xD304)", lambda d: d.soft_reset())
        self._started()
        self._wait_for_firmware()

    def data_ready(self) -> bool:
        return int(self._call("get data ready (0x0202)", lambda d: d.get_data_ready())) == 1

    def _drop_measurement(self) -> None:
        self._call("read measurement (0x0300)", lambda d: d.read_measurement_data())

    def read_measurement(self) -> GasSample:
        """Read the measurement now (it clears data-ready); :class:`InvalidReadingError` for a bad CO2."""
        co2, t, rh = self._call("read measurement (0x0300)", lambda d: d.read_measurement_data())
        co2, t, rh = float(co2), float(t), float(rh)
        t, rh = p.check_measurement(co2, t, rh, i2c.encode_measurement(co2, t, rh), port=self.device)
        return GasSample(stamp_s=self._clock.now(), co2_ppm=co2, temperature_c=t, humidity_rh=rh)

    # ------------------------------------------------------------------------------------------- transport

    def _require_open(self) -> Any:
        dev = self._dev
        if dev is None:
            raise DriverStateError("SCD30 I2C driver used before open() or after close()", port=self.device)
        return dev

    def _wait_for_firmware(self) -> Tuple[int, int]:
        deadline = self._clock.now() + self.open_timeout_s
        while True:
            try:
                return self.firmware_version()
            except (DeviceTimeoutError, ChecksumError, FrameError) as exc:
                last: HostDetectedError = exc
            if self._clock.now() >= deadline:
                raise DeviceTimeoutError(
                    f"SCD30 (I2C address 0x{self.address:02X}) did not answer the firmware request within "
                    f"{self.open_timeout_s:g} s; last error: {last}", port=self.device)
            self._clock.sleep(_OPEN_RETRY_S)

    def _call(self, what: str, fn: Callable[[Any], T]) -> T:
        """Run one Sensirion driver call, mapping its errors onto :mod:`drivers.errors`."""
        from sensirion_i2c_driver.errors import I2cChecksumError, I2cNackError, I2cTimeoutError, I2cTransceiveError
        dev = self._require_open()
        try:
            return fn(dev)
        except I2cChecksumError as exc:
            raise ChecksumError(f"{what}: {exc}", port=self.device, data=_raw(exc)) from None
        except (I2cNackError, I2cTimeoutError) as exc:
            raise DeviceTimeoutError(f"{what}: no acknowledge from address 0x{self.address:02X} ({exc})",
                                     port=self.device) from None
        except I2cTransceiveError as exc:
            err = exc.transceiver_error
            if isinstance(err, OSError) and err.errno in _NO_ACK_ERRNOS:
                raise DeviceTimeoutError(f"{what}: no acknowledge from address 0x{self.address:02X} ({err})",
                                         port=self.device) from None
            raise ConnectionLostError(f"{what}: I2C transfer failed: {err}", port=self.device) from None
        except OSError as exc:
            raise ConnectionLostError(f"{what}: I2C bus failed: {exc}", port=self.device) from None
        except (ValueError, TypeError, IndexError, struct.error) as exc:      # a short or malformed read
            raise FrameError(f"{what}: malformed reply: {exc}", port=self.device) from None


def _raw(exc: Exception) -> Optional[bytes]:
    data = getattr(exc, "received_data", None)
    return bytes(data) if isinstance(data, (bytes, bytearray)) else None
