"""Sensirion SCD30 over I2C: the pure codecs (hardware-protocols.md section 2.4).

Bus: 7-bit address 0x61, at most 100 kHz (Sensirion recommends <= 50 kHz), the master must allow clock
stretching (up to 30 ms; 150 ms once a day), no repeated START. A transfer is a 16-bit big-endian command, then
for a "set" one 16-bit argument followed by its CRC-8; a "get" is the command, a pause of >= 3 ms, then a read of
words, each followed by its CRC-8. CRC-8: polynomial 0x31, init 0xFF, not reflected, no final XOR
(``crc8(b'\\xbe\\xef') == 0x92``). A measurement is 18 bytes: three big-endian binary32 floats (CO2 ppm, T C, RH %),
each as two words with their CRCs.

The host side of the wire is Sensirion's own driver (``sensirion-i2c-scd30`` on ``sensirion-i2c-driver``, used by
:mod:`drivers.scd30.i2c_driver`); these codecs serve the emulator (:mod:`sim.scd30_i2c_emulator`) and the tests that
check the bytes Sensirion's driver puts on the bus.
"""

from __future__ import annotations

import struct
from typing import Optional, Tuple

from drivers.errors import ChecksumError, FrameError

ADDRESS = 0x61
MAX_BUS_HZ = 100_000

CMD_START_CONTINUOUS = 0x0010        # argument: ambient pressure mbar (0 or 700-1400)
CMD_STOP_CONTINUOUS = 0x0104
CMD_MEASUREMENT_INTERVAL = 0x4600    # get, or set with an argument (2-1800 s)
CMD_DATA_READY = 0x0202
CMD_READ_MEASUREMENT = 0x0300
CMD_ASC = 0x5306
CMD_FORCED_RECALIBRATION = 0x5204
CMD_TEMPERATURE_OFFSET = 0x5403
CMD_ALTITUDE = 0x5102
CMD_FIRMWARE_VERSION = 0xD100
CMD_SOFT_RESET = 0xD304

COMMANDS = (CMD_START_CONTINUOUS, CMD_STOP_CONTINUOUS, CMD_MEASUREMENT_INTERVAL, CMD_DATA_READY,
            CMD_READ_MEASUREMENT, CMD_ASC, CMD_FORCED_RECALIBRATION, CMD_TEMPERATURE_OFFSET, CMD_ALTITUDE,
            CMD_FIRMWARE_VERSION, CMD_SOFT_RESET)
MEASUREMENT_BYTES = 18


def crc8(data: bytes) -> int:
    """Sensirion CRC-8: poly 0x31, init 0xFF, no reflection, no final XOR. ``crc8(b'\\xbe\\xef') == 0x92``."""
    crc = 0xFF
    for b in bytes(data):
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x31) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def encode_words(words) -> bytes:
    """16-bit words, big-endian, each followed by its CRC-8 (what the sensor sends, and a set's argument)."""
    out = bytearray()
    for w in words:
        if isinstance(w, bool) or not isinstance(w, int) or not 0 <= w <= 0xFFFF:
            raise ValueError(f"word must be an integer in [0, 65535], got {w!r}")
        pair = struct.pack(">H", w)
        out += pair + bytes((crc8(pair),))
    return bytes(out)


def decode_words(raw: bytes, port: Optional[str] = None) -> Tuple[int, ...]:
    """Words of a read (``MSB LSB CRC`` each); :class:`ChecksumError` naming the word, :class:`FrameError` for a
    length that is not a multiple of 3."""
    raw = bytes(raw)
    if len(raw) % 3:
        raise FrameError(f"I2C read of {len(raw)} bytes is not a whole number of word+CRC triples",
                         port=port, data=raw)
    words = []
    for i in range(0, len(raw), 3):
        pair, got = raw[i:i + 2], raw[i + 2]
        want = crc8(pair)
        if got != want:
            raise ChecksumError(f"CRC-8 of word {i // 3} ({pair.hex(' ').upper()}) is {got:02X}, expected {want:02X}",
                                port=port, data=raw)
        words.append(struct.unpack(">H", pair)[0])
    return tuple(words)


def encode_command(command: int, argument: Optional[int] = None) -> bytes:
    """The bytes a master writes: the command (big-endian, no CRC), then the argument word with its CRC."""
    if command not in COMMANDS:
        raise ValueError(f"0x{command:04X} is not an SCD30 I2C command")
    head = struct.pack(">H", command)
    return head if argument is None else head + encode_words([argument])


def decode_command(tx: bytes) -> Tuple[int, Optional[int]]:
    """``(command, argument or None)`` of a master's write; :class:`FrameError` / :class:`ChecksumError`."""
    tx = bytes(tx)
    if len(tx) not in (2, 5):
        raise FrameError(f"I2C write of {len(tx)} bytes: expected a 2-byte command, optionally with one "
                         f"argument word and its CRC (5 bytes)", data=tx)
    command = struct.unpack(">H", tx[:2])[0]
    if len(tx) == 2:
        return command, None
    return command, decode_words(tx[2:])[0]


def encode_measurement(co2_ppm: float, temperature_c: float, humidity_rh: float) -> bytes:
    """18 bytes: three big-endian binary32 floats as six words with CRCs."""
    raw = struct.pack(">fff", co2_ppm, temperature_c, humidity_rh)
    return encode_words(struct.unpack(">6H", raw))


def decode_measurement(raw: bytes, port: Optional[str] = None) -> Tuple[float, float, float]:
    """The inverse of :func:`encode_measurement` (CRCs checked)."""
    words = decode_words(raw, port)
    if len(words) != 6:
        raise FrameError(f"a measurement is {MEASUREMENT_BYTES} bytes, got {len(bytes(raw))}", port=port,
                         data=bytes(raw))
    co2, t, rh = struct.unpack(">fff", struct.pack(">6H", *words))
    return co2, t, rh
