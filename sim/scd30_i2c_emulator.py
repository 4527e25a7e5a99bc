"""A Sensirion SCD30 on I2C, emulated at the transceiver level of Sensirion's ``sensirion-i2c-driver``.

:class:`SCD30I2cEmulator` has the interface of ``sensirion_i2c_driver.LinuxI2cTransceiver`` (``API_VERSION`` 1,
``description``, ``channel_count``, ``transceive(slave_address, tx_data, rx_length, read_delay, timeout)`` returning
``(status, error, rx_data)``, ``open``/``close``), so Sensirion's own ``I2cConnection`` / ``I2cChannel`` /
``Scd30Device`` stack runs on top of it unchanged, exactly as it runs on ``/dev/i2c-N``: the bytes it writes are
parsed with the SCD30's I2C command set and real CRC-8 (:mod:`drivers.scd30.i2c_protocol`), and the replies carry
real CRC-8.

The sensor itself (measurement interval, first-order response, noise, calibration, soft reset, NVM state) is the
register model of :class:`sim.scd30_emulator.SCD30Emulator`, used without its pty (never ``start()`` it); its
:class:`~sim.scd30_emulator.SCD30Faults` apply here too: ``drop_replies`` and ``disconnected`` NACK,
``corrupt_crc_replies`` flips the CRC-8 of every word of a read, the reading knobs (NaN, negative, out of range,
``zero_after_start``, ``bad_climate_readings``) change the measurement, ``delay_s`` stretches the clock (the
emulator sleeps on the model's clock). :meth:`hang_up` makes the bus vanish (``OSError`` ENODEV, as an unplugged
USB-I2C adapter). A write to another address, an unknown command, an argument out of range or a bad argument CRC
is NACKed, as the sensor does not acknowledge it; so is everything during the reboot after a soft reset.
"""

from __future__ import annotations

import errno
import struct
from typing import Dict, List, Optional, Tuple

from drivers.errors import ChecksumError, FrameError
from drivers.scd30 import i2c_protocol as i2c
from drivers.scd30 import protocol as mb
from sim.scd30_emulator import RegisterError, SCD30Emulator

STATUS_OK = 0
STATUS_NACK = 2

# I2C command -> (register of the model, words read by a "get", whether a "set" takes an argument)
_GET: Dict[int, int] = {
    i2c.CMD_MEASUREMENT_INTERVAL: mb.REG_MEASUREMENT_INTERVAL,
    i2c.CMD_DATA_READY: mb.REG_DATA_READY,
    i2c.CMD_ASC: mb.REG_ASC,
    i2c.CMD_FORCED_RECALIBRATION: mb.REG_FORCED_RECALIBRATION,
    i2c.CMD_TEMPERATURE_OFFSET: mb.REG_TEMPERATURE_OFFSET,
    i2c.CMD_ALTITUDE: mb.REG_ALTITUDE,
    i2c.CMD_FIRMWARE_VERSION: mb.REG_FIRMWARE_VERSION,
}
_SET: Dict[int, int] = {
    i2c.CMD_START_CONTINUOUS: mb.REG_START_CONTINUOUS,
    i2c.CMD_MEASUREMENT_INTERVAL: mb.REG_MEASUREMENT_INTERVAL,
    i2c.CMD_ASC: mb.REG_ASC,
    i2c.CMD_FORCED_RECALIBRATION: mb.REG_FORCED_RECALIBRATION,
    i2c.CMD_TEMPERATURE_OFFSET: mb.REG_TEMPERATURE_OFFSET,
    i2c.CMD_ALTITUDE: mb.REG_ALTITUDE,
}
_SET_NO_ARG: Dict[int, Tuple[int, int]] = {
    i2c.CMD_STOP_CONTINUOUS: (mb.REG_STOP_CONTINUOUS, 1),
    i2c.CMD_SOFT_RESET: (mb.REG_SOFT_RESET, 1),
}


class SCD30I2cEmulator:
    """The transceiver a :class:`drivers.scd30.i2c_driver.SCD30I2cSensor` is given instead of a Linux one.

    ``model`` is an UNSTARTED :class:`SCD30Emulator` (its clock, faults and registers are used). The last command
    written is remembered, so a read without a write (``tx_data`` None) reads its answer again, as on the chip.
    """

    API_VERSION = 1

    def __init__(self, model: SCD30Emulator, device: str = "/dev/i2c-emulated", address: int = i2c.ADDRESS):
        self.model = model
        self.device = device
        self.address = address
        self.transfers: List[Tuple[int, Optional[bytes], Optional[int]]] = []   # (address, tx, rx_length)
        self.nacks = 0
        self._last_command: Optional[int] = None
        self._gone = False
        self._open = False

    # --- the LinuxI2cTransceiver interface

    @property
    def description(self) -> str:
        return self.device

    @property
    def channel_count(self) -> None:
        return None

    def open(self) -> None:
        if self._gone:
            raise OSError(errno.ENOENT, f"No such file or directory: '{self.device}'")
        self._open = True

    def close(self) -> None:
        self._open = False

    def hang_up(self) -> None:
        """The adapter is unplugged: every later transfer raises ``OSError`` ENODEV."""
        self._gone = True

    def transceive(self, slave_address: int, tx_data: Optional[bytes], rx_length: Optional[int],
                   read_delay: float, timeout: float) -> Tuple[int, Optional[Exception], bytes]:
        if self._gone:
            raise OSError(errno.ENODEV, "No such device")
        self.transfers.append((slave_address, tx_data, rx_length))
        m, f = self.model, self.model.faults
        if slave_address != self.address or f.disconnected or m.booting():
            return self._nack(f"no device acknowledged address 0x{slave_address:02X}")
        if f.delay_s > 0:
            m.clock.sleep(f.delay_s)
        try:
            if tx_data:
                command, arg = i2c.decode_command(tx_data)
                self._last_command = command
                if arg is not None:
                    if command not in _SET:
                        return self._nack(f"command 0x{command:04X} takes no argument")
                    m.write_register(_SET[command], arg)
                elif command in _SET_NO_ARG:
                    m.write_register(*_SET_NO_ARG[command])
                elif command not in _GET and command != i2c.CMD_READ_MEASUREMENT:
                    return self._nack(f"command 0x{command:04X} needs an argument")
        except (FrameError, ChecksumError, RegisterError) as exc:
            return self._nack(str(exc))
        if not rx_length:
            return STATUS_OK, None, b""
        if read_delay > 0:
            m.clock.sleep(read_delay)
        if f.drop_replies > 0:
            f.drop_replies -= 1
            return self._nack("reply dropped (fault knob)")
        try:
            reply = self._reply(self._last_command)
        except RegisterError as exc:
            return self._nack(str(exc))
        if reply is None:
            return self._nack("read without a preceding get command")
        if f.corrupt_crc_replies > 0:
            f.corrupt_crc_replies -= 1
            reply = bytes(b ^ 0xFF if i % 3 == 2 else b for i, b in enumerate(reply))
        return STATUS_OK, None, reply[:rx_length] + b"\xff" * max(0, rx_length - len(reply))

    # --- internals

    def _reply(self, command: Optional[int]) -> Optional[bytes]:
        m = self.model
        if command == i2c.CMD_READ_MEASUREMENT:
            raw = m.read_registers(mb.REG_READ_MEASUREMENT, mb.MEASUREMENT_REGISTERS)
            return i2c.encode_words(struct.unpack(">6H", raw))
        if command in _GET:
            word = struct.unpack(">H", m.read_registers(_GET[command], 1))[0]
            return i2c.encode_words([word])
        return None

    def _nack(self, why: str) -> Tuple[int, Optional[Exception], bytes]:
        self.nacks += 1
        return STATUS_NACK, OSError(errno.EREMOTEIO, f"Remote I/O error ({why})"), b""
