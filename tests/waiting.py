"""Polling helper for tests of threaded drivers and Zenoh sessions (delivery is asynchronous)."""

import time


def wait_until(pred, timeout_s: float = 3.0, poll_s: float = 0.01) -> bool:
    """Poll ``pred`` until it is true or ``timeout_s`` of wall time passes; return its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return pred()
