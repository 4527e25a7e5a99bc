"""One error hierarchy for every driver.

Messages name the port, the bytes in hex, and what was expected versus received. ``DeviceReportedError`` (the
device said something is wrong: E-stop, motor fault, an exception code) is kept apart from host-detected errors
(timeouts, checksum failures, malformed frames, bad readings).
"""

from __future__ import annotations

from typing import Optional


def hexbytes(data: bytes) -> str:
    """``b'\\x55\\x0e'`` -> ``'55 0E'``."""
    return " ".join(f"{b:02X}" for b in data)


class DriverError(Exception):
    """Base of every driver error. ``port`` names the device (URL, path or Zenoh key)."""

    def __init__(self, message: str, *, port: Optional[str] = None, data: Optional[bytes] = None):
        self.port = port
        self.data = data
        parts = [f"[{port}]" if port else "", message]
        if data is not None:
            parts.append(f"(bytes: {hexbytes(data) or '<none>'})")
        super().__init__(" ".join(p for p in parts if p))


class DriverStateError(DriverError):
    """A call out of lifecycle order: used before open, moved before arm, used after close."""


class HostDetectedError(DriverError):
    """Something the host detected on the link."""


class DeviceTimeoutError(HostDetectedError):
    """No (complete) answer within the timeout."""


class ChecksumError(HostDetectedError):
    """A frame whose checksum/CRC does not match; the driver stays usable (resync on the next frame)."""


class FrameError(HostDetectedError):
    """A malformed frame: wrong header, length, address, function code or echo."""


class InvalidReadingError(HostDetectedError):
    """A reading that is NaN, negative, out of the device's range, or stale."""


class ConnectionLostError(HostDetectedError):
    """The port or session went away."""


class DeviceReportedError(DriverError):
    """The device itself reports a fault (E-stop, motor fault, low battery, a Modbus exception)."""
