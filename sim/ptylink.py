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


class NullModem:
    """Two ptys joined master to master by a thread (``fieldste-nullmodem``): what one side's program writes on
    ``port_a`` the other reads on ``port_b`` and back, like two serial ports on a null-modem cable. For running a
    third-party slave (a pymodbus server) that opens a port path itself, opposite our driver."""

    def __init__(self) -> None:
        import threading
        self.a, self.b = PtyLink(), PtyLink()
        self.port_a, self.port_b = self.a.port, self.b.port
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="fieldste-nullmodem", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        fds = {self.a.master_fd: self.b, self.b.master_fd: self.a}
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(list(fds), [], [], 0.02)
            except (OSError, ValueError):
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                if data:
                    try:
                        fds[fd].write(data)
                    except OSError:
                        pass

    def close(self) -> None:
        """Stop the thread and close both ptys. Idempotent."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.a.close()
        self.b.close()

    def __enter__(self) -> NullModem:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
