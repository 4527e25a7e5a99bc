"""A simulated clock: ``sleep`` advances time instantly and lets listeners (the simulated world) integrate."""

from __future__ import annotations

import threading
from typing import Callable, List

Listener = Callable[[float, float], None]


class SimClock:
    """Implements :class:`drivers.interfaces.Clock` in simulated time.

    ``sleep(dt)`` advances time in sub-steps of at most ``max_dt_s`` and calls each listener with
    ``(t_prev, t_now)`` per sub-step, so kinematics integrate at a fixed resolution.
    """

    def __init__(self, start_s: float = 0.0, max_dt_s: float = 0.05):
        self._t = float(start_s)
        self._max_dt = float(max_dt_s)
        self._listeners: List[Listener] = []
        self._lock = threading.RLock()

    def now(self) -> float:
        return self._t

    def add_listener(self, fn: Listener) -> None:
        self._listeners.append(fn)

    def remove_listener(self, fn: Listener) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    def sleep(self, dt_s: float) -> None:
        if dt_s <= 0:
            return
        with self._lock:
            end = self._t + dt_s
            while self._t < end - 1e-12:
                prev = self._t
                self._t = min(end, prev + self._max_dt)
                for fn in list(self._listeners):
                    fn(prev, self._t)
