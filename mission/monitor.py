"""``fieldste monitor``: a live view of one or more robots' telemetry (mission/telemetry.py) over Zenoh.

- :class:`MonitorModel` is the per-robot view model, fed sample by sample (thread-safe, no I/O): latest phase,
  pose and trajectory, reading, estimate with its belief summary, decision time, health, and alive/lost from the
  liveliness token. :meth:`MonitorModel.snapshot` returns frozen :class:`RobotView` records.
- :class:`Monitor` subscribes a session to ``fieldste/<robot|*>/**`` and to the liveliness tokens and feeds a
  model from the zenoh callbacks.
- :func:`render_snapshot` (pure) is the terminal dashboard's text; :func:`render_map` draws trajectory, belief
  points, estimate (with its std_xy circle) and current pose of every robot as an RGB array and
  :func:`write_map_png` writes it as PNG (with :func:`mission.plot.write_png`).

The monitor only reads (it declares no publisher), so it works behind ``deploy/zenoh-monitor-acl.json5``.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import zenoh

from drivers.errors import DriverError
from drivers.interfaces import Clock, MonotonicClock
from drivers.zenoh_session import ZenohSessionConfig, open_session, release
from mission.plot import write_png
from mission.telemetry import (
    ALIVE,
    PREFIX,
    TELEMETRY_PORT,
    TOPICS,
    DecisionMsg,
    EstimateMsg,
    HealthMsg,
    PhaseMsg,
    PoseMsg,
    ReadingMsg,
    TelemetryDecodeError,
    check_robot_id,
    decode_payload,
    parse_key,
    subscription_key,
)

MAX_TRAJECTORY = 20000          # points kept per robot (oldest dropped)
MIN_STEP_M = 1e-3               # a pose closer than this to the last trajectory point is not appended
DEFAULT_CONNECT = f"tcp/127.0.0.1:{TELEMETRY_PORT}"
CLEAR = "\x1b[H\x1b[2J"

# ---------------------------------------------------------------------------------------------------------------
# The view model


@dataclass(frozen=True)
class RobotView:
    """What the monitor knows about one robot. Times ``*_s`` are on the monitor's clock; ``alive`` is None
    until a liveliness token (or its loss) has been seen."""

    robot_id: str
    alive: Optional[bool]
    alive_changed_s: Optional[float]
    last_msg_s: Optional[float]
    phase: Optional[PhaseMsg]
    pose: Optional[PoseMsg]
    trajectory_xy_m: Tuple[Tuple[float, float], ...]
    travelled_m: float
    reading: Optional[ReadingMsg]
    n_readings: int
    estimate: Optional[EstimateMsg]
    decision: Optional[DecisionMsg]
    health: Optional[HealthMsg]
    received: int
    undecodable: int
    last_error: Optional[str]


class _Robot:
    def __init__(self, robot_id: str):
        self.robot_id = robot_id
        self.alive: Optional[bool] = None
        self.alive_changed_s: Optional[float] = None
        self.last_msg_s: Optional[float] = None
        self.latest: Dict[str, object] = {}
        self.trajectory: List[Tuple[float, float]] = []
        self.travelled_m = 0.0
        self.n_readings = 0
        self.received = 0
        self.undecodable = 0
        self.last_error: Optional[str] = None

    def view(self) -> RobotView:
        g = self.latest.get
        return RobotView(self.robot_id, self.alive, self.alive_changed_s, self.last_msg_s, g("phase"), g("pose"),
                         tuple(self.trajectory), self.travelled_m, g("reading"), self.n_readings, g("estimate"),
                         g("decision"), g("health"), self.received, self.undecodable,
                         self.last_error)  # type: ignore[arg-type]


class MonitorModel:
    """Per-robot state built from telemetry samples; every method is safe to call from zenoh threads."""

    def __init__(self, robot: str = "*"):
        self.robot = robot if robot == "*" else check_robot_id(robot)
        self._lock = threading.Lock()
        self._robots: Dict[str, _Robot] = {}
        self.ignored = 0            # samples on keys that are not telemetry (e.g. fieldste/<id>/cmd)

    def _get(self, robot_id: str) -> _Robot:
        r = self._robots.get(robot_id)
        if r is None:
            r = self._robots[robot_id] = _Robot(robot_id)
        return r

    def on_sample(self, key: str, payload: bytes, now_s: float) -> None:
        """Fold one sample in; undecodable payloads are counted on their robot, foreign keys are ignored."""
        try:
            robot_id, topic = parse_key(key)
        except ValueError:
            with self._lock:
                self.ignored += 1
            return
        if topic not in TOPICS or (self.robot != "*" and robot_id != self.robot):
            with self._lock:
                self.ignored += 1
            return
        try:
            msg = decode_payload(topic, payload)
        except TelemetryDecodeError as exc:
            with self._lock:
                r = self._get(robot_id)
                r.received += 1
                r.undecodable += 1
                r.last_error = str(exc)
            return
        with self._lock:
            r = self._get(robot_id)
            r.received += 1
            r.last_msg_s = now_s
            r.latest[topic] = msg
            if topic == "reading":
                r.n_readings += 1
            elif isinstance(msg, PoseMsg) and math.isfinite(msg.x_m) and math.isfinite(msg.y_m):
                p = (msg.x_m, msg.y_m)
                if r.trajectory:
                    d = math.hypot(p[0] - r.trajectory[-1][0], p[1] - r.trajectory[-1][1])
                    if d < MIN_STEP_M:
                        return
                    r.travelled_m += d
                r.trajectory.append(p)
                if len(r.trajectory) > MAX_TRAJECTORY:
                    del r.trajectory[0]

    def on_liveliness(self, key: str, alive: bool, now_s: float) -> None:
        """A liveliness token ``fieldste/<id>/alive`` appeared (``alive``) or went away."""
        try:
            robot_id, topic = parse_key(key)
        except ValueError:
            return
        if topic != ALIVE or (self.robot != "*" and robot_id != self.robot):
            return
        with self._lock:
            r = self._get(robot_id)
            r.alive = bool(alive)
            r.alive_changed_s = now_s

    def snapshot(self) -> Dict[str, RobotView]:
        """Frozen views of every robot seen so far, by id."""
        with self._lock:
            return {rid: r.view() for rid, r in sorted(self._robots.items())}


class Monitor:
    """Subscribes ``session`` (an open ``zenoh.Session``, not closed here, or a
    :class:`drivers.zenoh_session.ZenohSessionConfig`, opened and closed here) to the telemetry of ``robot``
    (``*``: every robot) and feeds a :class:`MonitorModel`."""

    def __init__(self, session: Union[zenoh.Session, ZenohSessionConfig], robot: str = "*",
                 clock: Optional[Clock] = None):
        self.model = MonitorModel(robot)
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self._owns = isinstance(session, ZenohSessionConfig)
        self._session: Optional[zenoh.Session] = open_session(session) if self._owns else session  # type: ignore
        self._subs: list = []
        try:
            self._subs.append(self._session.liveliness().declare_subscriber(  # type: ignore[union-attr]
                f"{PREFIX}/{self.model.robot}/{ALIVE}", self._on_token, history=True))
            self._subs.append(self._session.declare_subscriber(  # type: ignore[union-attr]
                subscription_key(self.model.robot), self._on_sample))
        except BaseException:
            self.close()
            raise

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            if sample.kind == zenoh.SampleKind.PUT:
                self.model.on_sample(str(sample.key_expr), sample.payload.to_bytes(), self.clock.now())
        except Exception:  # pragma: no cover - never raise into zenoh
            pass

    def _on_token(self, sample: zenoh.Sample) -> None:
        try:
            self.model.on_liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, self.clock.now())
        except Exception:  # pragma: no cover - never raise into zenoh
            pass

    def snapshot(self) -> Dict[str, RobotView]:
        return self.model.snapshot()

    def connected(self) -> bool:
        """Whether the session reaches any other zenoh node (peer or router) now."""
        sess = self._session
        if sess is None:
            return False
        try:
            return bool(list(sess.info.peers_zid()) or list(sess.info.routers_zid()))
        except Exception:
            return False

    def close(self) -> None:
        """Undeclare the subscribers; close the session if this object opened it. Idempotent."""
        subs, self._subs = self._subs, []
        sess, self._session = self._session, None
        release(subs, sess, close_session=self._owns)

    def __enter__(self) -> Monitor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------------------------
# The dashboard text


def _f(v: float, fmt: str = ".2f") -> str:
    return "?" if v is None or not math.isfinite(v) else format(v, fmt)


def _ago(t: Optional[float], now_s: Optional[float]) -> str:
    if t is None or now_s is None:
        return ""
    return f" ({max(0.0, now_s - t):.1f} s ago)"


def _robot_lines(v: RobotView, now_s: Optional[float]) -> List[str]:
    if v.alive is None:
        alive = "alive ?"
    elif v.alive:
        alive = "ALIVE"
    else:
        alive = "LOST" + _ago(v.alive_changed_s, now_s)
    head = f"== {v.robot_id}  {alive}"
    if v.phase is not None:
        head += f"  phase {v.phase.phase}  step {v.phase.step}"
        if v.phase.reason:
            head += f"  ({v.phase.reason})"
    head += f"  last message{_ago(v.last_msg_s, now_s) or (' -' if v.last_msg_s is None else '')}"
    lines = [head]
    if v.pose is not None:
        p = v.pose
        lines.append(f"  pose      x {_f(p.x_m)} m  y {_f(p.y_m)} m  yaw {_f(math.degrees(p.yaw_rad), '.1f')} deg"
                     f"   trajectory {len(v.trajectory_xy_m)} pts, {v.travelled_m:.2f} m")
    if v.reading is not None:
        r = v.reading
        lines.append(f"  reading   {_f(r.co2_ppm, '.1f')} ppm (background {_f(r.background_ppm, '.1f')}) -> "
                     f"{_f(r.concentration_mg_m3, '.4g')} mg/m^3 at ({_f(r.x_m)}, {_f(r.y_m)})"
                     f"   {v.n_readings} reading(s)")
    if v.estimate is not None:
        e = v.estimate
        lines.append(f"  estimate  x {_f(e.mean_xyq[0])} y {_f(e.mean_xyq[1])} q {_f(e.mean_xyq[2], '.3g')}"
                     f"  std {_f(e.std_xyq[0])}/{_f(e.std_xyq[1])}/{_f(e.std_xyq[2], '.3g')}"
                     f"  std_xy {_f(e.std_xy_m)} m  {'CONVERGED' if e.converged else 'searching'}"
                     f"  belief {len(e.belief_xyq)} of {e.n_particles} particles, n_eff {_f(e.n_eff, '.0f')}")
    if v.decision is not None:
        d = v.decision
        lines.append(f"  decision  step {d.step}  heading {_f(math.degrees(d.heading_rad), '.1f')} deg"
                     f"  {_f(d.compute_ms, '.1f')} ms" + (f"  {d.policy}" if d.policy else "")
                     + ("  (adjusted to stay inside)" if d.adjusted else ""))
    if v.health is not None:
        h = v.health
        drv = " ".join(f"{k}={s}" for k, s in sorted(h.drivers.items()))
        lines.append(f"  health    {h.level.upper()}  [{', '.join(h.conditions) or 'no conditions'}]"
                     + (f"  drivers: {drv}" if drv else ""))
    if v.undecodable:
        lines.append(f"  ! {v.undecodable} undecodable sample(s), last: {v.last_error}")
    return lines


def render_snapshot(view: Union[Mapping[str, RobotView], RobotView], now_s: Optional[float] = None) -> str:
    """The dashboard text for a snapshot (``{id: RobotView}`` or one view); ``now_s`` (the monitor's clock)
    adds message and loss ages. Pure."""
    views = {view.robot_id: view} if isinstance(view, RobotView) else dict(view)
    lines = [f"fieldste monitor: {len(views)} robot(s)"]
    if not views:
        lines.append("  no telemetry seen yet")
    for rid in sorted(views):
        lines.extend(_robot_lines(views[rid], now_s))
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------------------
# The map picture
# Written with mission/plot.py's PNG writer; the canvas here takes any bounds and several robots.

_PALETTE = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (23, 190, 207))


def _bounds(views: Mapping[str, RobotView], area_m: Optional[Sequence[float]]) -> Tuple[float, float, float, float]:
    if area_m is not None:
        return tuple(float(v) for v in area_m)  # type: ignore[return-value]
    for v in views.values():
        if v.phase is not None and v.phase.area_m is not None:
            return v.phase.area_m
    xs: List[float] = []
    ys: List[float] = []
    for v in views.values():
        pts = list(v.trajectory_xy_m)
        if v.estimate is not None:
            pts += [(p[0], p[1]) for p in v.estimate.belief_xyq] + [v.estimate.mean_xyq[:2]]
        for x, y in pts:
            if math.isfinite(x) and math.isfinite(y):
                xs.append(x)
                ys.append(y)
    if not xs:
        return (0.0, 1.0, 0.0, 1.0)
    return (min(xs) - 0.5, max(xs) + 0.5, min(ys) - 0.5, max(ys) + 0.5)


class _Canvas:
    def __init__(self, bounds: Tuple[float, float, float, float], size_px: int, margin_px: int = 12):
        x0, x1, y0, y1 = bounds
        span = max(x1 - x0, y1 - y0, 1e-6)
        self.x0, self.y0 = x0 - (span - (x1 - x0)) / 2, y0 - (span - (y1 - y0)) / 2
        self.scale = (size_px - 2 * margin_px) / span
        self.m = margin_px
        self.n = size_px
        self.img = np.full((size_px, size_px, 3), 255, np.uint8)

    def px(self, x: float, y: float) -> Tuple[int, int]:
        """Area (x, y) -> (column, row), y up."""
        return (int(round(self.m + (x - self.x0) * self.scale)),
                int(round(self.n - 1 - self.m - (y - self.y0) * self.scale)))

    def dot(self, c: int, r: int, color: Sequence[int], rad: int = 0) -> None:
        r0, r1, c0, c1 = max(r - rad, 0), min(r + rad + 1, self.n), max(c - rad, 0), min(c + rad + 1, self.n)
        if r0 < r1 and c0 < c1:
            rr, cc = np.mgrid[r0:r1, c0:c1]
            mask = (rr - r) ** 2 + (cc - c) ** 2 <= rad * rad + rad
            self.img[rr[mask], cc[mask]] = color

    def line(self, a: Tuple[int, int], b: Tuple[int, int], color: Sequence[int], width: int = 0) -> None:
        n = max(abs(b[0] - a[0]), abs(b[1] - a[1]), 1)
        for t in np.linspace(0.0, 1.0, n + 1):
            self.dot(int(round(a[0] + t * (b[0] - a[0]))), int(round(a[1] + t * (b[1] - a[1]))), color, width)

    def circle(self, center: Tuple[int, int], rad_px: float, color: Sequence[int]) -> None:
        n = max(16, int(2 * math.pi * rad_px))
        for a in np.linspace(0.0, 2 * math.pi, n, endpoint=False):
            self.dot(int(round(center[0] + rad_px * math.cos(a))), int(round(center[1] + rad_px * math.sin(a))),
                     color)


def render_map(views: Mapping[str, RobotView], size_px: int = 480,
               area_m: Optional[Sequence[float]] = None) -> np.ndarray:
    """An RGB ``(size_px, size_px, 3)`` uint8 map: 1 m grid and search area (``area_m`` = (x_lo, x_hi, y_lo,
    y_hi), else the one the robots published, else the data's extent), then per robot in its colour the belief
    points, the trajectory, the current pose with a heading tick, and the estimate (black cross, std_xy circle)."""
    cv = _Canvas(_bounds(views, area_m), int(size_px))
    x0, x1, y0, y1 = _bounds(views, area_m)
    for gx in range(int(math.ceil(x0)), int(math.floor(x1)) + 1):
        cv.line(cv.px(gx, y0), cv.px(gx, y1), (225, 225, 225))
    for gy in range(int(math.ceil(y0)), int(math.floor(y1)) + 1):
        cv.line(cv.px(x0, gy), cv.px(x1, gy), (225, 225, 225))
    corners = [cv.px(x0, y0), cv.px(x1, y0), cv.px(x1, y1), cv.px(x0, y1)]
    for i in range(4):
        cv.line(corners[i], corners[(i + 1) % 4], (120, 120, 120))
    for i, rid in enumerate(sorted(views)):
        v = views[rid]
        color = _PALETTE[i % len(_PALETTE)]
        light = tuple(int(255 - (255 - c) * 0.45) for c in color)
        if v.estimate is not None:
            for p in v.estimate.belief_xyq:
                if math.isfinite(p[0]) and math.isfinite(p[1]):
                    cv.dot(*cv.px(p[0], p[1]), light, 2)
        pts = [cv.px(x, y) for x, y in v.trajectory_xy_m]
        for a, b in zip(pts, pts[1:]):
            cv.line(a, b, color, 1)
        if v.pose is not None and math.isfinite(v.pose.x_m) and math.isfinite(v.pose.y_m):
            c = cv.px(v.pose.x_m, v.pose.y_m)
            tip = cv.px(v.pose.x_m + 0.3 * math.cos(v.pose.yaw_rad), v.pose.y_m + 0.3 * math.sin(v.pose.yaw_rad))
            cv.line(c, tip, color, 1)
            cv.dot(*c, color, 4)
        if v.estimate is not None and all(math.isfinite(u) for u in v.estimate.mean_xyq[:2]):
            c = cv.px(v.estimate.mean_xyq[0], v.estimate.mean_xyq[1])
            cv.line((c[0] - 6, c[1] - 6), (c[0] + 6, c[1] + 6), (0, 0, 0), 1)
            cv.line((c[0] - 6, c[1] + 6), (c[0] + 6, c[1] - 6), (0, 0, 0), 1)
            if math.isfinite(v.estimate.std_xy_m) and v.estimate.std_xy_m > 0:
                cv.circle(c, v.estimate.std_xy_m * cv.scale, (0, 0, 0))
    return cv.img


def write_map_png(views: Mapping[str, RobotView], path: Union[str, Path], size_px: int = 480,
                  area_m: Optional[Sequence[float]] = None) -> Path:
    """Write :func:`render_map` as a PNG file (parent folders created) and return its path."""
    return write_png(path, render_map(views, size_px, area_m))


# ---------------------------------------------------------------------------------------------------------------
# The command


def run(args: argparse.Namespace, clock: Optional[Clock] = None) -> int:
    """Run ``fieldste monitor`` (arguments in mission/cli.py). Exit status 0; 1 when ``--once`` saw no robot;
    2 when the session cannot open."""
    clk: Clock = clock if clock is not None else MonotonicClock()
    if args.robot != "*":
        check_robot_id(args.robot)
    connect = tuple(args.connect or ())
    listen = tuple(args.listen or ())
    if not connect and not listen:
        connect = (DEFAULT_CONNECT,)
    cfg = ZenohSessionConfig(mode=args.mode, connect=connect, listen=listen)
    duration = args.duration if args.duration is not None else (2.0 if args.once else math.inf)
    if not duration >= 0 or args.interval <= 0:
        raise ValueError(f"--duration must be >= 0 and --interval > 0, got {args.duration}, {args.interval}")
    try:
        mon = Monitor(cfg, robot=args.robot, clock=clk)
    except DriverError as exc:
        print(f"fieldste monitor: error: {exc}", file=sys.stderr)
        return 2
    with mon:
        t_end = clk.now() + duration
        try:
            while not args.once:
                now = clk.now()
                views = mon.snapshot()
                reach = "" if mon.connected() or not connect else (
                    f"NOT CONNECTED: nothing answers at {', '.join(connect)} (is the mission running, with "
                    f"telemetry on that endpoint?)\n")
                sys.stdout.write(CLEAR + render_snapshot(views, now) + reach +
                                 f"(Ctrl-C to quit; {cfg.describe()})\n")
                sys.stdout.flush()
                if args.png:
                    write_map_png(views, args.png)
                if now >= t_end:
                    return 0
                clk.sleep(min(args.interval, t_end - now))
            clk.sleep(duration)
        except KeyboardInterrupt:
            return 0
        views = mon.snapshot()
        sys.stdout.write(render_snapshot(views, clk.now()))
        if connect and not mon.connected():
            print(f"fieldste monitor: could not reach {', '.join(connect)}: nothing answers there (is the mission "
                  f"running, with telemetry on that endpoint?)", file=sys.stderr)
        if args.png:
            print(f"map written to {write_map_png(views, args.png)}")
        return 0 if views else 1
