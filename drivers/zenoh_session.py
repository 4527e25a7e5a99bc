"""Opening a Zenoh session from an explicit, typed configuration (shared by the pose source and telemetry).

Every key that decides where the session listens, connects and scouts is written explicitly (reference §4.1):
zenoh's defaults listen on ``tcp/[::]:0`` (all interfaces) and scout by multicast, which we never want
implicitly. An empty ``listen`` really means "listen nowhere".
"""

from __future__ import annotations

import json
import re
import socket
from dataclasses import dataclass, field
from typing import Any, Iterable, Optional, Tuple

import zenoh

from drivers.errors import ConnectionLostError
from fieldste.config import ConfigError

MODES = ("peer", "client", "router")
_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/\S+$")


@dataclass(frozen=True)
class ZenohSessionConfig:
    """Where a session listens and connects. Endpoints look like ``tcp/127.0.0.1:7447``.

    A FAST-LIO2 host runs ``zenoh-bridge-ros2dds``, a router listening on ``tcp/[::]:7447`` (reference §3.2):
    connect to it as a ``peer`` or ``client`` with ``connect: [tcp/<robot-ip>:7447]`` and no listen endpoint.
    """

    mode: str = field(default="peer", metadata={"choices": MODES, "doc": "peer, client or router"})
    #: endpoints to connect to (tcp/HOST:PORT)
    connect: Tuple[str, ...] = ()
    #: endpoints to listen on (tcp/IP:PORT)
    listen: Tuple[str, ...] = ()
    #: find peers by UDP multicast (off: only the endpoints given)
    multicast_scouting: bool = False
    #: learn peers from other peers
    gossip: bool = False

    def __post_init__(self) -> None:
        self.validate("")

    def validate(self, path: str) -> None:
        pre = f"{path}." if path else ""
        if self.mode not in MODES:
            raise ConfigError(f"{pre}mode: {self.mode!r} is not allowed; choose one of {list(MODES)}")
        for name in ("connect", "listen"):
            for i, ep in enumerate(getattr(self, name)):
                if not isinstance(ep, str) or not _ENDPOINT.match(ep):
                    raise ConfigError(f"{pre}{name}[{i}]: {ep!r} is not an endpoint like "
                                      f"'tcp/127.0.0.1:7447'")
        if self.mode == "client" and not self.connect and not self.multicast_scouting:
            raise ConfigError(f"{pre}connect: a client needs at least one connect endpoint (scouting is off)")
        if not self.connect and not self.listen and not self.multicast_scouting:
            raise ConfigError(f"{pre}connect/listen: both are empty and scouting is off; the session could "
                              f"never reach anyone")

    def describe(self) -> str:
        """A short text for error messages: ``peer connect=[tcp/127.0.0.1:7447] listen=[]``."""
        return f"{self.mode} connect=[{', '.join(self.connect)}] listen=[{', '.join(self.listen)}]"

    def to_zenoh(self) -> zenoh.Config:
        """The explicit :class:`zenoh.Config` (reference §4.1 keys)."""
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        conf.insert_json5("scouting/gossip/enabled", json.dumps(self.gossip))
        return conf


def open_session(cfg: ZenohSessionConfig) -> zenoh.Session:
    """Open a session; a failure (bad endpoint, a client that cannot reach its router) raises
    :class:`drivers.errors.ConnectionLostError` naming the endpoints."""
    try:
        return zenoh.open(cfg.to_zenoh())
    except zenoh.ZError as exc:
        raise ConnectionLostError(f"cannot open zenoh session: {exc}", port=cfg.describe()) from None


def release(entities: Iterable[Any], session: Optional[zenoh.Session], close_session: bool) -> None:
    """Undeclare subscribers, publishers and tokens (ignoring the errors of an already closed session), then close
    ``session`` if ``close_session`` (the caller opened it). ``None`` entries are skipped."""
    for ent in entities:
        if ent is None:
            continue
        try:
            ent.undeclare()
        except Exception:  # the session may already be closed
            pass
    if session is not None and close_session:
        session.close()


def tcp_endpoint(port: int, host: str = "127.0.0.1") -> str:
    """``tcp/127.0.0.1:<port>``."""
    return f"tcp/{host}:{int(port)}"


def loopback_pair(port: int) -> Tuple[ZenohSessionConfig, ZenohSessionConfig]:
    """Two loopback peer configs, scouting off: the first listens on ``port``, the second connects to it."""
    ep = tcp_endpoint(port)
    return ZenohSessionConfig(listen=(ep,)), ZenohSessionConfig(connect=(ep,))


def free_tcp_port() -> int:
    """A TCP port that was free on 127.0.0.1 a moment ago (bind to port 0 and read it back). For tests."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
