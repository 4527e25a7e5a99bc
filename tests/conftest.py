"""Shared fixtures: thread-leak guard and the --hw-* options that rerun driver checks on real hardware."""

from __future__ import annotations

import os
import threading
import time

import pytest


def _open_fds():
    """This process's open file descriptors that are ptys, sockets or serial devices (what a driver leaks)."""
    out = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(("socket:", "/dev/pts/", "/dev/ptmx", "/dev/tty")):
            out.add((fd, target))
    return out


def pytest_addoption(parser):
    parser.addoption("--hw-limo", default=None, help="serial URL of a real Limo base (e.g. /dev/ttyTHS0)")
    parser.addoption("--hw-scd30", default=None, help="serial URL of a real SCD30 (e.g. /dev/scd30)")
    parser.addoption("--hw-scd30-i2c", default=None, help="I2C bus of a real SCD30 (e.g. /dev/i2c-1)")
    parser.addoption("--hw-zenoh", default=None, help="Zenoh endpoint of a real FAST-LIO2 bridge (tcp/IP:7447)")


@pytest.fixture(autouse=True)
def no_leaked_ports():
    """Fail a test that leaves a pty, serial port or socket open (a driver or emulator not closed)."""
    before = _open_fds()
    yield
    deadline = time.monotonic() + 2.0
    while True:
        leaked = _open_fds() - before
        if not leaked or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert not leaked, f"test left ports open: {sorted(t for _, t in leaked)}"


@pytest.fixture(autouse=True)
def no_leaked_threads():
    """Fail a test that leaves a thread running (reader threads and Zenoh callbacks leak easily)."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 2.0
    while True:
        leaked = [t for t in threading.enumerate() if t not in before and t.is_alive() and not t.daemon
                  or (t not in before and t.is_alive() and t.name.startswith("fieldste"))]
        if not leaked or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not leaked, f"test leaked threads: {[t.name for t in leaked]}"


@pytest.fixture(autouse=True)
def no_leaked_signal_handlers():
    """Fail a test that leaves SIGINT or SIGTERM handled differently: a subprocess a later test starts inherits an
    ignored SIGINT, and Ctrl-C would no longer stop it."""
    import signal
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    after = {s: signal.getsignal(s) for s in before}
    changed = {signal.Signals(s).name: (before[s], after[s]) for s in before if after[s] != before[s]}
    for s in before:
        signal.signal(s, before[s])
    assert not changed, f"test left signal handlers changed: {changed}"
