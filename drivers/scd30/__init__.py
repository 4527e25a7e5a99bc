"""Sensirion SCD30 CO2 sensor: over Modbus RTU (``protocol``, ``driver``) or I2C (``i2c_protocol``, ``i2c_driver``, on
Sensirion's own sensirion-i2c-scd30 driver)."""

from __future__ import annotations

from drivers.scd30.driver import SCD30Sensor
from drivers.scd30.i2c_driver import SCD30I2cSensor
from drivers.scd30.protocol import ModbusExceptionError, crc16_modbus, decode_measurement

__all__ = ["ModbusExceptionError", "SCD30I2cSensor", "SCD30Sensor", "crc16_modbus", "decode_measurement"]
