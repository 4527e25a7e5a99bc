"""Sensirion SCD30 CO2 sensor: over Modbus RTU (``protocol``, ``driver``) or I2C (``i2c_protocol``, ``i2c_driver``, on
Sensirion's own sensirion-i2c-scd30 driver). :func:`make_scd30` builds either from the config's ``bus``."""

from __future__ import annotations

from typing import Optional, Tuple

from drivers.interfaces import Clock
from drivers.scd30.driver import FreshReads, SCD30Sensor
from drivers.scd30.i2c_driver import SCD30I2cSensor
from drivers.scd30.protocol import ModbusExceptionError, crc16_modbus, decode_measurement

BUSES = ("modbus", "i2c")


def make_scd30(bus: str, url: str, *, clock: Optional[Clock] = None, interval_s: int = 2, pressure_mbar: int = 0,
               open_timeout_s: float = 2.0, poll_s: float = 0.1, response_timeout_s: float = 0.2,
               retries: int = 2, boot_s: float = 2.0) -> Tuple[FreshReads, str]:
    """The SCD30 driver for ``bus`` (``"modbus"``: ``url`` is a serial URL; ``"i2c"``: an I2C bus device such as
    ``/dev/i2c-1``) and a one-line description naming the bus, for logs and ``mission --check``. The Modbus-only
    settings (``response_timeout_s``, ``retries``, ``boot_s``) are ignored on I2C."""
    if bus == "modbus":
        return (SCD30Sensor(url, clock=clock, interval_s=interval_s, pressure_mbar=pressure_mbar,
                            response_timeout_s=response_timeout_s, open_timeout_s=open_timeout_s, retries=retries,
                            poll_s=poll_s, boot_s=boot_s),
                f"drivers.scd30.SCD30Sensor {url} (bus modbus: Modbus RTU 19200 8N1, slave 0x61)")
    if bus == "i2c":
        return (SCD30I2cSensor(url, clock=clock, interval_s=interval_s, pressure_mbar=pressure_mbar,
                               open_timeout_s=open_timeout_s, poll_s=poll_s),
                f"drivers.scd30.SCD30I2cSensor {url} (bus i2c: address 0x61, Sensirion sensirion-i2c-scd30)")
    raise ValueError(f"SCD30 bus {bus!r} is not one of {list(BUSES)}")


__all__ = ["BUSES", "ModbusExceptionError", "SCD30I2cSensor", "SCD30Sensor", "crc16_modbus", "decode_measurement",
           "make_scd30"]
