"""A FAST-LIO2 + zenoh-bridge-ros2dds emulator: publishes the simulated robot's pose as CDR
``nav_msgs/msg/Odometry`` on a Zenoh key, from a thread, with fault knobs.

Like FAST-LIO2 (reference §3.1): frame ``camera_init``, child ``body``, twist all zeros, about 10 Hz, stamped
with wall time. It also declares a liveliness token so a subscriber notices at once when it goes away, and
timestamps every sample with its session's clock (``stamp_samples``), as the bridge (a zenoh router, timestamping
by default) does, so the subscriber can tell publishers apart (:func:`drivers.zenoh_pose.publisher_identity`).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from dataclasses import dataclass
from typing import Callable, List, Optional

import zenoh

from drivers.zenoh_pose import FrameTransform, OdometryMsg, encode_odometry
from drivers.zenoh_session import ZenohSessionConfig, open_session
from sim.world import RobotState


@dataclass
class PoseFaults:
    """Fault knobs, read by the publisher thread on every tick; set them from any thread."""

    paused: bool = False        # publish nothing (the pose goes stale) but keep the liveliness token
    garbage: bool = False       # publish malformed payloads instead, cycling through garbage_payloads()
    jump_x_m: float = 0.0       # offset added to the published pose, in the area frame (a LIO jump)
    jump_y_m: float = 0.0
    jump_yaw_rad: float = 0.0


def garbage_payloads(msg: OdometryMsg) -> List[bytes]:
    """Malformed variants of ``msg``'s CDR bytes, each of which a correct decoder must reject: empty,
    truncated, an XCDR2 header, a frame_id length running past the end, a NaN position, trailing junk."""
    good = encode_odometry(msg)
    nan_pose = bytearray(good)
    struct.pack_into("<d", nan_pose, 4 + 40, math.nan)      # position.x, body offset 40 for camera_init/body
    bad_len = bytearray(good)
    struct.pack_into("<I", bad_len, 4 + 8, 0x7FFF_FFFF)     # frame_id length
    return [b"", good[:100], b"\x00\x07\x00\x00" + good[4:], bytes(bad_len), bytes(nan_pose),
            good + b"\xde\xad\xbe\xef\x00"]


class PosePublisher:
    """Publishes ``state`` (area frame) as Odometry in the odometry frame: ``transform`` is the same
    odometry -> area transform the pose source applies; the publisher uses its inverse.

    ``liveliness_key`` may contain ``{key}``; ``None`` declares no token. ``start()`` opens the session
    (unless one is given), declares the publisher and the token and starts the thread ``fieldste-pose-pub``;
    ``stop()`` stops it, undeclares the token (the "publisher lost" fault) and closes the session.
    Idempotent; a context manager.
    """

    def __init__(self, session_cfg: Optional[ZenohSessionConfig], state: RobotState, key: str = "Odometry",
                 rate_hz: float = 10.0, transform: Optional[FrameTransform] = None,
                 faults: Optional[PoseFaults] = None, liveliness_key: Optional[str] = "{key}/alive",
                 stamp_clock: Callable[[], float] = time.time, big_endian: bool = False,
                 session: Optional[zenoh.Session] = None, stamp_samples: bool = True):
        if session_cfg is None and session is None:
            raise ValueError("PosePublisher needs session_cfg or an open session")
        if rate_hz <= 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.key = key
        self.state = state
        self.period_s = 1.0 / rate_hz
        self.transform = transform if transform is not None else FrameTransform()
        self.faults = faults if faults is not None else PoseFaults()
        self.liveliness_key = liveliness_key.format(key=key) if liveliness_key else None
        self.big_endian = big_endian
        self.stamp_samples = bool(stamp_samples)
        self._stamp_clock = stamp_clock
        self._session_cfg = session_cfg
        self._given_session = session
        self._session: Optional[zenoh.Session] = None
        self._publisher = None
        self._token = None
        self._thread: Optional[threading.Thread] = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.published = 0          # good samples put
        self.garbage_published = 0

    @property
    def zid(self) -> str:
        """The zenoh id (hex) of this publisher's session, as :func:`publisher_identity` reports it."""
        if self._session is None:
            raise RuntimeError("publisher not started")
        return str(self._session.zid())

    def current_message(self) -> OdometryMsg:
        """The message the next tick would publish (with the jump applied)."""
        x, y, yaw = self.state.get()
        f = self.faults
        ox, oy, oyaw = self.transform.to_odom(x + f.jump_x_m, y + f.jump_y_m, yaw + f.jump_yaw_rad)
        return OdometryMsg.planar(self._stamp_clock(), ox, oy, oyaw)

    def start(self) -> None:
        with self._lock:
            if self._thread is not None:
                return
            self._session = self._given_session if self._given_session is not None \
                else open_session(self._session_cfg)  # type: ignore[arg-type]
            self._publisher = self._session.declare_publisher(self.key)
            if self.liveliness_key:
                self._token = self._session.liveliness().declare_token(self.liveliness_key)
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="fieldste-pose-pub", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        garbage_i = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            f = self.faults
            if not f.paused:
                msg = self.current_message()
                ts = self._session.new_timestamp() if self.stamp_samples else None  # type: ignore[union-attr]
                if f.garbage:
                    bad = garbage_payloads(msg)
                    self._publisher.put(bad[garbage_i % len(bad)], timestamp=ts)  # type: ignore[union-attr]
                    garbage_i += 1
                    self.garbage_published += 1
                else:
                    self._publisher.put(encode_odometry(msg, big_endian=self.big_endian),  # type: ignore
                                        timestamp=ts)
                    self.published += 1
            next_t += self.period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def stop(self) -> None:
        with self._lock:
            thread, self._thread = self._thread, None
            if thread is None and self._session is None:
                return
            self._stop.set()
            if thread is not None:
                thread.join()
            for ent in (self._token, self._publisher):
                if ent is not None:
                    ent.undeclare()
            self._token = self._publisher = None
            sess, self._session = self._session, None
            if sess is not None and sess is not self._given_session:
                sess.close()

    def __enter__(self) -> PosePublisher:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
