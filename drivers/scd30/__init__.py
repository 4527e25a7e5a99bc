"""Sensirion SCD30 CO2 sensor over Modbus RTU: pure codecs (``protocol``) and the driver (``driver``)."""

from __future__ import annotations

from drivers.scd30.driver import SCD30Sensor
from drivers.scd30.protocol import ModbusExceptionError, crc16_modbus, decode_measurement

__all__ = ["ModbusExceptionError", "SCD30Sensor", "crc16_modbus", "decode_measurement"]
