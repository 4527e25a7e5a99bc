"""A pseudo-terminal pair for emulators: the emulator holds the master fd, the driver opens ``port`` (the slave's
path) with ``serial.serial_for_url`` exactly as it would open ``/dev/ttyTHS1``."""

from __future__ import annotations

import os
import select
import termios
import tty
from typing import Optional


class PtyLink:
    """The master side of a pty. ``read(n, timeout_s)`` returns b'' on timeout; ``write`` writes all bytes."""

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        attrs = termios.tcgetattr(self._slave_fd)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave_fd, termios.TCSANOW, attrs)
        self.port = os.ttyname(self._slave_fd)
        self._closed = False

    def read(self, n: int = 4096, timeout_s: Optional[float] = 0.05) -> bytes:
        if self._closed:
            return b""
        r, _, _ = select.select([self.master_fd], [], [], timeout_s)
        if not r:
            return b""
        try:
            return os.read(self.master_fd, n)
        except OSError:
            return b""

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        view = memoryview(data)
        while view:
            n = os.write(self.master_fd, view)
            view = view[n:]

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for fd in (self.master_fd, self._slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass
